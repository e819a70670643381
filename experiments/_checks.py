"""Pass/fail checks for the experiment scripts that verify capabilities end to end
(`wall_capabilities.py`, `cilium_flux_gradient.py`): each check prints one line and is kept
in the report; `finish` writes the report as JSON and exits with status 1 if any failed."""

import json


class CheckReport:
    """A report `dict` (`.report`, starting from `fields`) written to `path` by `finish`."""

    def __init__(self, path, **fields):
        self.path = path
        self.report = dict(fields)
        self.failed = []

    def check(self, name, ok, detail):
        print(f"[{'ok' if ok else 'FAILED'}] {name}: {detail}", flush=True)
        self.report.setdefault("checks", []).append(dict(name=name, ok=bool(ok), detail=detail))
        if not ok:
            self.failed.append(name)

    def finish(self):
        self.path.parent.mkdir(exist_ok=True)
        self.path.write_text(json.dumps(self.report, indent=1))
        print(f"wrote {self.path}")
        if self.failed:
            print("FAILED:", ", ".join(self.failed))
            raise SystemExit(1)
