"""How fast a stop stops and a stuck call times out (issue 21): printed figures, no asserts.

With the real plant, trajectory and disturbance FMUs (build/fmus, or --fmu-dir) and a PD
controller whose doStep never returns from t = 0.3 s (built here with pythonfmu, the source of
tests/test_hangs.py), it measures:

- **signal -> exit**: a stuck run (call timeout off) in ``python -m cosim run`` (the supervised
  child), ``run --in-process`` (the second signal; the first cannot end a stuck call there) and
  ``python -m cosim sweep`` with each executor (serial, processes, dask LocalCluster; two runs,
  the second stuck), for SIGINT to the process group (a Ctrl-C) and SIGTERM to the process;
  the time from the signal to the exit of the command, and whether any process it had started
  is still alive 1 s later;
- **stuck call -> timeout status**: ``--call-timeout 2``: the wall time of the stuck run minus
  that of the same run stopped at t = 0.3 s, minus 2 s, i.e. how late after the bound the
  watchdog ended it (run, and each sweep executor from the rows' ``wall_time_s``).

    .venv/bin/python benchmarks/bench_stops.py [--fmu-dir build/fmus] [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from test_hangs import HANG_SOURCE  # noqa: E402  (the one source of the hanging double)

PYTHON = sys.executable
HANG_T, H, LIMIT = 0.3, 1e-3, 2.0


def build_hang(root: Path) -> Path:
    from pythonfmu import FmuBuilder
    (root / "HangPd.py").write_text(HANG_SOURCE)
    return Path(FmuBuilder.build_FMU(root / "HangPd.py", dest=root))


def spec(root: Path, fmu: Path, grid: str) -> Path:
    path = root / f"spec-{abs(hash(grid))}.toml"
    path.write_text(textwrap.dedent(f"""
        samples = 1
        seed = 1
        [base]
        controller = ["{fmu}"]
        stop_time = 2.0
        step_size = {H}
        [vary]
        "controller.hang_time" = "grid({grid})"
    """))
    return path


def stop_latency(argv: list, ready, sig: int, twice: bool = False) -> tuple:
    """(seconds from the (last) signal to the exit, exit status, processes left alive)."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        ready(proc)
        kids = psutil.Process(proc.pid).children(recursive=True)
        send = (lambda: os.killpg(proc.pid, sig)) if sig == signal.SIGINT else \
            (lambda: os.kill(proc.pid, sig))
        send()
        if twice:
            time.sleep(0.5)
            send()
        sent = time.monotonic()
        proc.wait(60)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    time.sleep(1.0)
    alive = [k.pid for k in kids if k.is_running() and k.status() != psutil.STATUS_ZOMBIE]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    return took, proc.returncode, alive


def after_progress(proc) -> None:
    for line in proc.stderr:
        if "% (t=" in line:
            break
    time.sleep(1.5)     # t = 0.3 s is reached within 0.5 s of the first line


def after_row(out: Path):
    def ready(proc) -> None:
        runs = out / "runs.csv"
        while not (runs.is_file() and runs.read_text().count("\n") >= 2):
            if proc.poll() is not None:
                raise RuntimeError("the sweep ended early")
            time.sleep(0.1)
        time.sleep(1.0)
    return ready


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu-dir", type=Path, default=REPO / "build" / "fmus")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-stops-"))
    fmu = build_hang(root)
    run = [PYTHON, "-m", "cosim", "run", "--controller", str(fmu), "--fmu-dir",
           str(args.fmu_dir), "--set", f"controller.hang_time={HANG_T}", "--stop-time", "2",
           "--step-size", str(H), "--no-plots"]
    print(f"{'case':38s} {'signal':8s} {'signal->exit [s]':>22s}  status  left alive")
    for sig in (signal.SIGINT, signal.SIGTERM):
        cases = [("run (supervised child)", lambda i: run + ["--out", str(root / f"r{i}"),
                                                            "--call-timeout", "0"],
                  after_progress, False),
                 ("run --in-process (2nd signal)", lambda i: run + [
                     "--out", str(root / f"ip{i}"), "--in-process"], after_progress, True)]
        for ex in ("serial", "processes", "dask"):
            cases.append((f"sweep {ex}", lambda i, ex=ex: [
                PYTHON, "-m", "cosim", "sweep", str(spec(root, fmu, "[100, 0.3]")), "--out",
                str(root / f"s-{ex}-{sig}-{i}"), "--executor", ex, "--workers", "2",
                "--fmu-dir", str(args.fmu_dir), "--no-report", "--call-timeout", "0"],
                None, False))
        for name, argv_of, ready, twice in cases:
            times, codes, left = [], set(), []
            for i in range(args.repeats):
                argv = argv_of(f"{sig}-{i}")
                out = Path(argv[argv.index("--out") + 1])
                took, code, alive = stop_latency(argv, ready or after_row(out), sig, twice)
                times.append(took)
                codes.add(code)
                left += alive
            print(f"{name:38s} {signal.Signals(sig).name:8s} "
                  f"{statistics.median(times):8.2f} (max {max(times):5.2f})  "
                  f"{sorted(codes)}  {len(left)}")
    print()
    print(f"stuck call -> timeout status, --call-timeout {LIMIT:g} (lateness past the bound)")
    ok = subprocess.run(run[:run.index("--stop-time")] + ["--stop-time", str(HANG_T),
                        "--step-size", str(H), "--no-plots", "--quiet", "--out",
                        str(root / "ok")], capture_output=True)
    del ok
    import json
    base = json.loads((root / "ok" / "metrics.json").read_text())["wall_time_s"]
    late = []
    for i in range(args.repeats):
        subprocess.run(run + ["--quiet", "--out", str(root / f"t{i}"), "--call-timeout",
                              str(LIMIT)], capture_output=True)
        late.append(json.loads((root / f"t{i}" / "metrics.json").read_text())["wall_time_s"]
                    - base - LIMIT)
    print(f"{'run':38s} {statistics.median(late):8.2f} s (max {max(late):.2f})")
    for ex in ("serial", "processes", "dask"):
        out = root / f"ts-{ex}"
        subprocess.run([PYTHON, "-m", "cosim", "sweep", str(spec(root, fmu, "[0.3]")), "--out",
                        str(out), "--executor", ex, "--workers", "1", "--fmu-dir",
                        str(args.fmu_dir), "--no-report", "--quiet", "--call-timeout",
                        str(LIMIT)], capture_output=True)
        with open(out / "runs.csv") as f:
            row = next(csv.DictReader(f))
        print(f"{'sweep ' + ex + ' (' + row['status'] + ')':38s} "
              f"{float(row['wall_time_s']) - base - LIMIT:8.2f} s")


if __name__ == "__main__":
    main()
