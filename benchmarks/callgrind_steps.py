"""Instructions per call of the math behind each doStep, counted by callgrind (benchmark, not a
test: it prints, asserts nothing).

    python benchmarks/callgrind_steps.py [--fmu-dir build/fmus] [--calls 2000] [--pure]

Wall times on a shared machine move with its load; instruction counts do not. For each call
kind (the FNN-BSMC and BSMC controllers' ``step``, the reference's ``values``, the
disturbance's ``evaluate``, the plant's ``step``) this runs Python under
``valgrind --tool=callgrind`` twice, with 0 and with ``--calls`` calls after the same set-up,
and prints the difference divided by the number of calls: the instructions of one call,
set-up, imports and interpreter start excluded. The math is the package bundled in the plant
FMU of ``--fmu-dir`` (compiled where the build compiled it; ``--pure`` sets DUALARM_PURE=1),
so that two checkouts' builds can be compared: run it once in each. Inputs are those of a
point in the carry (t = 2.5 s). An instruction is no fixed time (cache misses, branches), so
the counts compare code, not seconds.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Each kind's set-up and the call it repeats, run with the bundled package as ``pk``.
KINDS = {
    "fnn-bsmc step": ("c = m('fnn_bsmc').FnnBsmcController(m('params').FnnBsmcParams())",
                      "c.step(2.5, 1e-3, q, qd, qr, qdr, qddr)"),
    "bsmc step": ("c = m('bsmc').BsmcController(m('params').BsmcParams())",
                  "c.step(2.5, 1e-3, q, qd, qr, qdr, qddr)"),
    "reference values": ("c = m('trajectory').Reference(m('params').TrajectoryParams())",
                         "c.values(2.5)"),
    "disturbance evaluate": ("c = m('disturbance').DisturbanceSource("
                             "m('params').DisturbanceParams(scenario=2))", "c.evaluate(2.5)"),
    # what the DisturbanceSource FMU calls since issue 25 (no such method before)
    "disturbance values": ("c = m('disturbance').DisturbanceSource("
                           "m('params').DisturbanceParams(scenario=2))", "c.values(2.5)"),
    # The uncontrolled plant leaves its speed range within a few hundred steps: each call
    # restores the state of t = 2.5 s first; "plant set_state" is that restore alone, to be
    # subtracted.
    "plant step": ("c = m('plant').RobotPlant(m('params').RobotParams(), n_substeps=4); "
                   "c.reset(); c.initialize(2.5, q.tolist(), qd.tolist(), 1.0); "
                   "s0 = c.get_state()",
                   "c.set_state(s0); c.step(2.5, 1e-3, [1.0, -2.0, 0.5, 0.3], 0.0 * q, 1.0)"),
    "plant set_state": ("c = m('plant').RobotPlant(m('params').RobotParams(), n_substeps=4); "
                        "c.reset(); c.initialize(2.5, q.tolist(), qd.tolist(), 1.0); "
                        "s0 = c.get_state()", "c.set_state(s0)"),
}

_SCRIPT = """
import importlib, sys
import numpy as np
name, kind, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
m = lambda module: importlib.import_module(name + "." + module)
q = np.array([1.0, 1.5, 2.4, -1.5]); qd = np.array([0.1, 0.2, -0.1, 0.05])
qr = q + 0.01; qdr = qd + 0.02; qddr = np.array([0.3, -0.2, 0.1, 0.4])
setup, call = KINDS[kind]
exec(setup)
exec(call)                       # once outside the count: first-call caches are set-up
code = compile(call, "call", "exec")
for _ in range(n):
    exec(code)
"""


def instructions(resources: Path, package: str, kind: str, calls: int, pure: bool) -> int:
    """Total instructions of one callgrind run (``summary:`` of its output file)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        # A fixed hash seed: the same dict and set layouts in both runs of a pair.
        env = dict(os.environ, PYTHONPATH=str(resources), DUALARM_PURE="1" if pure else "0",
                   PYTHONHASHSEED="0")
        script = f"KINDS = {KINDS!r}\n{_SCRIPT}"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        sys.executable, "-c", script, package, kind, str(calls)],
                       env=env, check=True, capture_output=True, timeout=1800)
        match = re.search(r"^summary:\s+(\d+)", out.read_text(), re.MULTILINE)
        return int(match.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("--fmu-dir", type=Path, default=REPO / "build" / "fmus")
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--pure", action="store_true", help="the pure-Python math")
    parser.add_argument("--kind", action="append", choices=sorted(KINDS),
                        help="only these kinds (repeatable; default: all)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(args.fmu_dir / "DualArmRobot.fmu") as archive:
            archive.extractall(tmp)
        resources = Path(tmp) / "resources"
        package = next(p.name for p in resources.iterdir()
                       if re.fullmatch(r"dualarm_[0-9a-f]+", p.name))
        print(f"{package} from {args.fmu_dir}, {'pure' if args.pure else 'as built'}, "
              f"{args.calls} calls")
        for kind in args.kind or KINDS:
            base = instructions(resources, package, kind, 0, args.pure)
            total = instructions(resources, package, kind, args.calls, args.pure)
            print(f"  {kind:22s} {(total - base) / args.calls:10.0f} instructions a call",
                  flush=True)


if __name__ == "__main__":
    main()
