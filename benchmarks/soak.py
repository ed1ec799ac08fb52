"""Soak run (not a CI test): a long Case 2 co-simulation through the fmpy master.

    python benchmarks/soak.py [--stop-time 600] [--step-size 1e-3] [--carry hold|stretch]
                              [--fmu-dir DIR] [--json FILE]

Runs the interface's system (FNN-BSMC, Case 2, Gauss-Seidel, h = 1 ms) for ``--stop-time``
simulated seconds (600 s = 600 000 steps, a few minutes of wall time) and reports, at every
tenth of the run (the master's progress callback), the resident set size (VmRSS from
/proc/self/status) and how much of it is the recorded table.

Why the table is subtracted: the master preallocates the result with ``np.empty`` (rows x 50
columns x 8 bytes, 240 MB for 600 s); the kernel maps those pages lazily, so RSS grows by
exactly the rows written so far. "Growth beyond the table" = RSS(t) - RSS(start) - bytes of the
rows written by t; a leak in the FMUs or the master (per-step allocations, log messages,
pythonfmu references) shows there, the table does not.

The reference: the semicircle ends at t_g + pi / phi = 8 s and the trajectory then holds its end
point (its qd_ref, qdd_ref are 0). A longer semicircle is not reachable (the circle's radius and
centre fix the path), and repeating the carry would need a periodic reference the trajectory
does not have. ``--carry hold`` (default) keeps the interface's reference: after 8 s the loop
regulates a fixed pose while the Case 2 sinusoidal disturbances (and the load-mass step) keep
acting, so the controller, its RBF adaptation and the plant's grasp forces still work every
step. ``--carry stretch`` instead sets ``trajectory.phi = pi / (stop - t_g)`` so that the same
(reachable) semicircle is carried slowly over the whole run.

The FMUs are built from the current sources into a temporary folder unless --fmu-dir is given.

Measured here (2 cores, both modes at once, 600 s, 443 us/step, 266 s wall each): status ok, all
600 001 x 50 values finite. hold: RSS 46 MiB before the run, 100.7 MiB at t = 60 s (table
22.9 MiB), 305.8 MiB at t = 600 s (table 228.9 MiB); beyond the table 31.8 MiB at 60 s and
30.9 MiB at 600 s (-0.9 MiB: no growth; the ~31 MiB are the four FMUs' code and interpreter
state, loaded once). max |e| over 8-68 s 0.0038 0.0052 0.0021 0.0053 rad, over the last 60 s
0.0027 0.0032 0.0020 0.0024 rad (no drift of the adaptation). stretch: beyond the table 41.2 MiB
at 60 s, 40.1 MiB at 600 s (-1.1 MiB); max |e| last 60 s 0.0024 0.0031 0.0020 0.0023 rad.

Again after the speed work of issue 6 (hold mode alone, 600 s): 116 s wall (193 us/step), status
ok, all values finite; RSS 50.3 MiB at the start, beyond the table 33.1 MiB at 60 s and 31.2 MiB
at 600 s (-1.8 MiB: the glue's per-request plans and the memoised path check do not grow);
max |e| over 8-68 s 0.0042 0.0050 0.0022 0.0057 rad, last 60 s 0.0027 0.0032 0.0022 0.0024 rad.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def vm_rss_bytes() -> int:
    """Current resident set size of this process [bytes] (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def peak_rss_bytes() -> int:
    """Peak resident set size so far [bytes] (ru_maxrss is in KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def build_fmus(dest: Path) -> Path:
    sys.path.insert(0, str(REPO))
    import build_fmus
    build_fmus.build_all(dest)
    return dest


def main(argv: list | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=600.0)
    parser.add_argument("--step-size", type=float, default=1e-3)
    parser.add_argument("--carry", choices=("hold", "stretch"), default="hold")
    parser.add_argument("--fmu-dir", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)

    from cosim.engine.master import simulate
    from cosim.robot.system import default_system

    fmu_dir = args.fmu_dir or build_fmus(Path(tempfile.mkdtemp(prefix="soak_fmus_")))
    overrides = {}
    if args.carry == "stretch":
        overrides["trajectory.phi"] = math.pi / (args.stop_time - 2.0)
    system = default_system(2, "fnn-bsmc", fmu_dir, overrides)
    n_steps = round(args.stop_time / args.step_size)
    samples = []
    rss0 = vm_rss_bytes()
    wall0 = time.perf_counter()

    def progress(fraction: float, t: float, wall: float) -> None:
        samples.append({"fraction": fraction, "t": t, "wall_s": wall, "rss": vm_rss_bytes(),
                        "peak_rss": peak_rss_bytes()})
        print(f"soak: t={t:8.1f} s  wall={wall:7.1f} s  RSS={samples[-1]['rss'] / 2**20:8.1f} MiB",
              flush=True)

    # In this process: the RSS measured here is then the master's and the FMUs' own.
    result = simulate(system, args.stop_time, args.step_size, "gauss-seidel",
                      progress=progress, isolation="none")
    wall = time.perf_counter() - wall0
    n_cols = len(result.columns)
    row_bytes = 8 * n_cols
    for s in samples:
        rows = round(s["t"] / args.step_size) + 1
        s["table_bytes"] = rows * row_bytes
        s["growth_beyond_table"] = s["rss"] - rss0 - s["table_bytes"]

    data = result.data
    finite = bool(np.all(np.isfinite(data)))
    e = result.vector("plant.q[{}]") - result.vector("trajectory.q_ref[{}]")
    tail = result.time >= args.stop_time - 60.0
    first_minute = (result.time >= 8.0) & (result.time <= 68.0)
    report = {
        "stop_time_s": args.stop_time, "step_size_s": args.step_size, "steps": n_steps,
        "carry": args.carry, "status": result.status, "finite": finite,
        "columns": n_cols, "table_mib": data.nbytes / 2**20,
        "wall_s": wall, "us_per_step": 1e6 * wall / n_steps,
        "rss_start_mib": rss0 / 2**20,
        "samples": [{k: (v / 2**20 if k in ("rss", "peak_rss", "table_bytes",
                                            "growth_beyond_table") else v)
                     for k, v in s.items()} for s in samples],
        "max_abs_error_rad": np.max(np.abs(e), axis=0).tolist(),
        "max_abs_error_8_to_68_s_rad": np.max(np.abs(e[first_minute]), axis=0).tolist(),
        "max_abs_error_last_60_s_rad": np.max(np.abs(e[tail]), axis=0).tolist(),
        "max_abs_tau_last_60_s": np.max(np.abs(result.vector("controller.tau[{}]")[tail]),
                                        axis=0).tolist(),
    }
    first, last = report["samples"][0], report["samples"][-1]
    print(f"soak: {args.stop_time:g} s simulated, {n_steps} steps, {wall:.0f} s wall "
          f"({report['us_per_step']:.0f} us/step), status {result.status!r}, finite {finite}")
    print(f"soak: RSS start {rss0 / 2**20:.1f} MiB; at t={first['t']:g} s "
          f"{first['rss']:.1f} MiB (table {first['table_bytes']:.1f} MiB, growth beyond "
          f"{first['growth_beyond_table']:.1f} MiB); at t={last['t']:g} s {last['rss']:.1f} MiB "
          f"(table {last['table_bytes']:.1f} MiB, growth beyond "
          f"{last['growth_beyond_table']:.1f} MiB); peak {last['peak_rss']:.1f} MiB; growth "
          f"beyond the table from t={first['t']:g} s to t={last['t']:g} s: "
          f"{last['growth_beyond_table'] - first['growth_beyond_table']:+.1f} MiB")
    print("soak: max |e| [rad] 8-68 s " + " ".join(f"{v:.3g}" for v in
                                                  report["max_abs_error_8_to_68_s_rad"])
          + "; last 60 s " + " ".join(f"{v:.3g}" for v in report["max_abs_error_last_60_s_rad"]))
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if finite and result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
