"""jaxfil: differentiable Brownian microhydrodynamics of active filaments, in JAX.

The model is that of Laskar & Adhikari, "Brownian microhydrodynamics of active filaments",
Soft Matter 11, 9073 (2015). Importing jaxfil turns on float64 in JAX (`jax_enable_x64`) and
JAX's persistent compilation cache in a per-user directory (`enable_compilation_cache`).
"""

import importlib.metadata

import jax

jax.config.update("jax_enable_x64", True)

from ._cache import (  # noqa: E402
    CompileTime as CompileTime,
    compilation_cache_dir as compilation_cache_dir,
    default_cache_dir as default_cache_dir,
    enable_compilation_cache as enable_compilation_cache,
)

# JAX's persistent compilation cache in a per-user directory (a directory JAX was already
# given is kept; `JAXFIL_COMPILATION_CACHE=off` disables it): see `enable_compilation_cache`.
enable_compilation_cache()

from . import wall as wall  # noqa: E402
from ._classify import (  # noqa: E402
    STATES as STATES,
    Classification as Classification,
    classify as classify,
    classify_run as classify_run,
)
from ._cycle_observables import (  # noqa: E402
    CycleObservables as CycleObservables,
    cycle_observables as cycle_observables,
)
from ._ensemble import (  # noqa: E402
    simulate_ensemble as simulate_ensemble,
    stack_filaments as stack_filaments,
)
from ._export import export_run as export_run  # noqa: E402
from ._fitting import (  # noqa: E402
    PARAMETERS as PARAMETERS,
    FitResult as FitResult,
    aligned_distance as aligned_distance,
    fit as fit,
    fourier_magnitudes as fourier_magnitudes,
    pair_distance_distance as pair_distance_distance,
    phase_shift_distance as phase_shift_distance,
    turning_angles as turning_angles,
    with_parameters as with_parameters,
)
from ._flowfield import (  # noqa: E402
    best_plane as best_plane,
    flow_on_plane as flow_on_plane,
    plane_grid as plane_grid,
    plot_filament_flow as plot_filament_flow,
    plot_flow as plot_flow,
    plot_single_sphere_modes as plot_single_sphere_modes,
)
from ._fluctuations import (  # noqa: E402
    entropy_production_rate as entropy_production_rate,
    gibbs_covariance as gibbs_covariance,
    solve_lyapunov as solve_lyapunov,
    stationary_covariance as stationary_covariance,
)
from ._geometry import (  # noqa: E402
    active_axes as active_axes,
    arc as arc,
    bond_lengths as bond_lengths,
    bonds as bonds,
    curvature_vectors as curvature_vectors,
    frenet_frame as frenet_frame,
    helix as helix,
    straight as straight,
    tangents as tangents,
)
from ._h5md import RunFile as RunFile, read_run as read_run  # noqa: E402
from ._hydro import (  # noqa: E402
    angular_velocity_from_forces as angular_velocity_from_forces,
    angular_velocity_from_stresslets as angular_velocity_from_stresslets,
    angular_velocity_from_torques as angular_velocity_from_torques,
    flow_from_forces as flow_from_forces,
    flow_from_quadrupoles as flow_from_quadrupoles,
    flow_from_stresslets as flow_from_stresslets,
    mobility_matrix as mobility_matrix,
    rotation_mobility_matrix as rotation_mobility_matrix,
    velocity_from_forces as velocity_from_forces,
    velocity_from_quadrupoles as velocity_from_quadrupoles,
    velocity_from_stresslets as velocity_from_stresslets,
    velocity_from_torques as velocity_from_torques,
)
from ._integrate import (  # noqa: E402
    SolveError as SolveError,
    Trajectory as Trajectory,
    brownian_dynamics as brownian_dynamics,
    default_solver as default_solver,
    simulate as simulate,
)
from ._limit_cycle import LimitCycle as LimitCycle, limit_cycle as limit_cycle  # noqa: E402
from ._model import ActiveFilament as ActiveFilament  # noqa: E402
from ._observables import (  # noqa: E402
    DissipatedPower as DissipatedPower,
    angular_velocity as angular_velocity,
    bead_velocities as bead_velocities,
    beat_amplitude as beat_amplitude,
    bending_modes as bending_modes,
    best_fit_plane as best_fit_plane,
    centre_of_mass as centre_of_mass,
    centre_of_mass_velocity as centre_of_mass_velocity,
    curvature_chi as curvature_chi,
    curvature_omega as curvature_omega,
    dissipated_power as dissipated_power,
    dominant_frequency as dominant_frequency,
    local_active_velocities as local_active_velocities,
    local_angular_velocity as local_angular_velocity,
    planarity as planarity,
    signed_curvature as signed_curvature,
    tangent_angles as tangent_angles,
    tip_trajectory as tip_trajectory,
)
from ._potentials import (  # noqa: E402
    bending_energy as bending_energy,
    bond_energy as bond_energy,
    clamp_energy as clamp_energy,
    potential_forces as potential_forces,
    self_avoidance_energy as self_avoidance_energy,
    self_avoidance_forces as self_avoidance_forces,
)
from ._rosenbrock import Rodas5P as Rodas5P  # noqa: E402
from ._run import resume as resume, run as run  # noqa: E402
from ._stability import (  # noqa: E402
    ScanResult as ScanResult,
    Spectrum as Spectrum,
    StationaryState as StationaryState,
    count_zero_modes as count_zero_modes,
    growth_rate as growth_rate,
    jacobian as jacobian,
    scan as scan,
    spectrum as spectrum,
    stability_threshold as stability_threshold,
    stationary_state as stationary_state,
    straight_stationary_state as straight_stationary_state,
)
from ._suspension import (  # noqa: E402
    Suspension as Suspension,
    lattice_carpet as lattice_carpet,
    lattice_suspension as lattice_suspension,
    plot_suspension as plot_suspension,
    simulate_suspension as simulate_suspension,
)
from ._sweep import (  # noqa: E402
    load_sweep as load_sweep,
    plot_sweep as plot_sweep,
    read_member as read_member,
    read_sweep as read_sweep,
    run_member as run_member,
    sweep as sweep,
    sweep_members as sweep_members,
)

try:
    __version__ = importlib.metadata.version("jaxfil")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+unknown"
