"""Array type aliases used across jaxfil (shapes in the names, units in the docstrings)."""

from typing import Union

from jaxtyping import Array, ArrayLike, Float

#: Bead or field-point positions, one row per point, shape `(N, 3)` (length).
Positions = Float[Array, "n 3"]
#: Field points at which a flow is evaluated, shape `(P, 3)` (length).
Points = Float[Array, "p 3"]
#: One 3-vector per bead (forces, torques, velocities), shape `(N, 3)`.
Vectors = Float[Array, "n 3"]
#: One symmetric traceless 3x3 tensor per bead, shape `(N, 3, 3)`.
Tensors = Float[Array, "n 3 3"]
#: A scalar that may be a Python float or a 0-d (possibly traced) array.
Scalar = Union[float, Float[ArrayLike, ""]]
#: Per-bead scalars, or one scalar for all beads: shape `()` or `(N,)`.
ScalarOrProfile = Union[float, Float[ArrayLike, ""], Float[ArrayLike, " n"]]
#: A dense square matrix, e.g. the `(3N, 3N)` mobility.
Matrix = Float[Array, "m m"]
