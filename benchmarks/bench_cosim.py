"""Co-simulation speed against the FMI floor (benchmark, not a test: it prints, asserts nothing).

    python benchmarks/bench_cosim.py [--path both|compiled|pure] [--repeats 5] [--stop-time 8]
                                     [--cpu 0] [--json FILE]

``--path both`` (the default) runs everything below twice, each in its own process: on the
compiled math (compile_math.py) and on the pure-Python math (``DUALARM_PURE=1``), then prints
the two side by side with the targets of issue 14. The FMUs are built once per process (the
compiled modules come from the build cache); the monolithic run imports the math package
bundled in the plant FMU, so that it runs the same code as the FMUs on either path.

Each path: all in one process, pinned to one core (``--cpu``), on FMUs built from this checkout:

1. the 8 s Case 2 co-simulation at h = 1 ms, FNN-BSMC, fmpy engine (Gauss-Seidel): wall time of
   ``cosim.engine.master.simulate`` (instantiation, initialization and all steps) and the real-time
   factor RTF = simulated s / wall s, in this process (``cosim``; the floors too) and in the
   supervised child that users get by default (``cosim_child``), with the start-up of the child
   from one-step runs;
2. the FMI floor: the same master, system and connections stepping five trivial FMUs with the
   same variables whose doStep does nothing (``floor_fmus.py``), in two flavours: on this
   project's FMU glue (``glue``, the floor of our FMUs) and on bare pythonfmu (``plain``);
3. the monolithic run of the same loop (``dualarm.closed_loop.simulate``, timed around the whole
   call like the co-simulation);
4. the per-doStep cost of each FMU, and of set inputs + doStep + get outputs, in the real run,
   and the same of its trivial twin on the glue floor;
5. the cost against the number of RBF neurons (25, 100, 400) and the plant's RK4 substeps
   (1, 2, 4, 8), from shorter runs, and the full run's RTF with 1, 2 and 4 substeps.

Runs 1-3 are interleaved and repeated; the figures are medians (the machine is noisy). The
targets of issue 6 are printed with the measured values; see benchmarks/README.md.

With ``--path both``, two more measurements can be added to the same run (issue 25):

- ``--quick-start``: the README's quick-start command (its first ``sh`` block, read from the
  README) in a fresh clone of this checkout's HEAD, in a temporary folder with an empty build
  cache; the wall time of each ``&&`` part (venv and install, build_fmus.py, run, compare)
  and of the whole. Uncommitted changes are not in the clone.
- ``--sweep EXECUTORS``: ``benchmarks/bench_sweep.py --executors EXECUTORS`` (e.g.
  ``processes,dask``) with ``--sweep-runs`` runs, its output printed as it comes: the sweep
  throughput and Dask's overhead per run.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for path in (REPO, REPO / "benchmarks"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import numpy as np  # noqa: E402

import build_fmus  # noqa: E402
import floor_fmus  # noqa: E402
from cosim.engine import fmi2_instance as fmu_instance, master  # noqa: E402
from cosim.robot.system import default_system  # noqa: E402

#: How each path is selected in the environment of its process (dualarm/__init__.py).
PATH_ENV = {"compiled": "0", "pure": "1"}


#: Grasp time of the default scenario [s]: the plant's grasp forces act from here on.
T_GRASP = 2.0


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import fmpy
    import pythonfmu
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "fmpy": fmpy.__version__,
            "pythonfmu": getattr(pythonfmu, "__version__", "?"), "platform": platform.platform()}


def timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def cosim_wall(fmu_dir: Path, stop_time: float, overrides=None,
               isolation: str = "none") -> tuple[float, object]:
    """Wall time of one run; in this process by default (the per-step timers patch it)."""
    system = default_system(2, "fnn-bsmc", fmu_dir, overrides)
    wall, result = timed(lambda: master.simulate(system, stop_time, 1e-3,
                                                 isolation=isolation))
    if result.status != "ok":
        raise SystemExit(f"co-simulation failed: {result.status}")
    return wall, result


class StepTimer:
    """Patches the master's per-instance calls to record their durations [ns]."""

    def __init__(self) -> None:
        self.do_step: dict[str, list] = {}
        self.exchange: dict[str, list] = {}
        self._saved = None

    def __enter__(self) -> "StepTimer":
        slave = fmu_instance.FmuInstance
        self._saved = (slave.set_inputs, slave.do_step, slave.get_outputs)
        set_inputs, do_step, get_outputs = self._saved
        clock = time.perf_counter_ns
        timer = self

        def timed_set(s, current, t, phase="step"):
            s._bench_t0 = clock()
            set_inputs(s, current, t, phase)

        def timed_step(s, t, h):
            t0 = clock()
            do_step(s, t, h)
            timer.do_step.setdefault(s.name, []).append(clock() - t0)

        def timed_get(s, t, call="doStep", phase="step"):
            get_outputs(s, t, call, phase)
            if call == "doStep":
                timer.exchange.setdefault(s.name, []).append(clock() - s._bench_t0)

        slave.set_inputs, slave.do_step, slave.get_outputs = timed_set, timed_step, timed_get
        return self

    def __exit__(self, *exc) -> None:
        slave = fmu_instance.FmuInstance
        slave.set_inputs, slave.do_step, slave.get_outputs = self._saved

    @staticmethod
    def medians_us(table: dict, last: int | None = None) -> dict:
        """Median [us] per instance, of the ``last`` samples only if given."""
        return {k: statistics.median(v[-last:] if last else v) / 1e3 for k, v in table.items()}


def per_step(fmu_dir: Path, stop_time: float, overrides=None,
             after: float = 0.0) -> tuple[dict, dict]:
    """Median doStep and set + doStep + get [us] per instance, of the steps from ``after`` on."""
    with StepTimer() as timer:
        cosim_wall(fmu_dir, stop_time, overrides)
    last = round((stop_time - after) / 1e-3) if after > 0.0 else None
    return timer.medians_us(timer.do_step, last), timer.medians_us(timer.exchange, last)


def bundled_math(fmu: Path, dest: Path):
    """The math package bundled in ``fmu`` (``dualarm_<tag>``), imported from its resources:
    the same modules, compiled or pure, as the FMUs run."""
    shutil.unpack_archive(str(fmu), str(dest), "zip")
    name = f"dualarm_{build_fmus.source_tag()}"
    sys.path.insert(0, str(dest / "resources"))
    return importlib.import_module(name), importlib.import_module(f"{name}.closed_loop")


def compile_seconds(tmp: Path) -> float:
    """Wall time of compiling the math package into an empty cache (what a first build adds)."""
    tag = build_fmus.source_tag()
    build_fmus._stage(tmp, tag)
    compile_math = build_fmus._compile_math_module()
    t0 = time.perf_counter()
    compile_math.compile_package(tmp / f"dualarm_{tag}", cache=tmp / "cache")
    return time.perf_counter() - t0


def quick_start_command(readme: Path) -> str:
    """The README's quick-start command: the first ``sh`` block after the "Quick start"
    heading, one line."""
    text = readme.read_text()
    block = text[text.index("## Quick start"):].split("```sh", 1)[1].split("```", 1)[0]
    return " ".join(block.split())


def quick_start_seconds() -> dict:
    """Wall time [s] of each ``&&`` part of the README's quick start and of all of them, run by
    bash in a fresh clone of HEAD (a temporary folder, so no build cache)."""
    command = quick_start_command(REPO / "README.md")
    parts = [part.strip() for part in command.split("&&")]
    times = {}
    with tempfile.TemporaryDirectory(prefix="bench_quick_start_") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True, timeout=300)
        t_all = time.perf_counter()
        for part in parts:
            t0 = time.perf_counter()
            subprocess.run(["bash", "-c", part], cwd=clone, check=True, timeout=1800,
                           stdout=subprocess.DEVNULL)
            times[part] = time.perf_counter() - t0
            print(f"  {times[part]:6.1f} s  {part}", flush=True)
        times["all"] = time.perf_counter() - t_all
    return times


def both_paths(argv: list[str], json_path: Path | None) -> None:
    """Run this benchmark once per path, each in a fresh process; print them side by side."""
    figures = {}
    with tempfile.TemporaryDirectory(prefix="bench_paths_") as tmp:
        for path, flag in PATH_ENV.items():
            out = Path(tmp) / f"{path}.json"
            print(f"=== {path} math (DUALARM_PURE={flag}) ===", flush=True)
            subprocess.run([sys.executable, __file__, *argv, "--path", path, "--json", str(out)],
                           env=dict(os.environ, DUALARM_PURE=flag), check=True)
            figures[path] = json.loads(out.read_text())
    c, p = figures["compiled"], figures["pure"]
    rows = [("cosim, 8 s Case 2 [s]", c["wall_s"]["cosim"], p["wall_s"]["cosim"]),
            ("RTF", c["rtf"], p["rtf"]),
            ("cosim in the child [s]", c["wall_s"]["cosim_child"], p["wall_s"]["cosim_child"]),
            ("monolithic [s]", c["wall_s"]["monolithic"], p["wall_s"]["monolithic"]),
            ("floor_glue [s]", c["wall_s"]["floor_glue"], p["wall_s"]["floor_glue"]),
            ("beyond the floor [us/step]", c["beyond_floor_us"], p["beyond_floor_us"])]
    rows += [(f"doStep {k} [us]", c["do_step_us"][k], p["do_step_us"][k])
             for k in c["do_step_us"]]
    print(f"\n{'figure':32s} {'compiled':>10s} {'pure':>10s}  ratio")
    for name, a, b in rows:
        print(f"{name:32s} {a:10.3f} {b:10.3f}  {b / a if a else float('nan'):5.2f}")
    print(f"compiling the math into an empty cache: {c['compile_s']:.1f} s "
          f"(a build with the cache warm: {c['build_s']:.1f} s for the five FMUs)")
    floor_us = c["per_macro_step_us"]["floor_glue"]
    step_us = c["per_macro_step_us"]["cosim"]
    print("\ntargets (issue 14, compiled path):")
    for name, met, text in [
            ("RTF >= 15 (stretch 20)", c["rtf"] >= 15.0, f"RTF {c['rtf']:.1f}"),
            ("step <= 1.8 x glue floor", step_us <= 1.8 * floor_us,
             f"{step_us:.1f} us vs 1.8 x {floor_us:.1f} us = {1.8 * floor_us:.1f} us")]:
        print(f"  [{'met' if met else 'NOT met'}] {name}: {text}")
    if json_path:
        json_path.write_text(json.dumps(figures, indent=2) + "\n")
        print(f"\nfigures written to {json_path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--path", choices=("both", *PATH_ENV), default="both",
                        help="the math to time: both (default, one process each), compiled "
                             "or pure")
    parser.add_argument("--repeats", type=int, default=5, help="repeats of runs 1-3 (median)")
    parser.add_argument("--stop-time", type=float, default=8.0, help="simulated time [s]")
    parser.add_argument("--scaling-time", type=float, default=3.0,
                        help="simulated time of each scaling run [s]; its steps after the "
                             "grasp at 2 s are timed")
    parser.add_argument("--cpu", type=int, default=0, help="core to pin to (-1: no pinning)")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    parser.add_argument("--quick-start", action="store_true",
                        help="also time the README's quick start in a fresh clone of HEAD")
    parser.add_argument("--sweep", metavar="EXECUTORS",
                        help="also run bench_sweep.py with these executors, e.g. processes,dask")
    parser.add_argument("--sweep-runs", type=int, default=32, help="runs of that sweep")
    args = parser.parse_args()
    if args.path == "both":
        both_paths(["--repeats", str(args.repeats), "--stop-time", repr(args.stop_time),
                    "--scaling-time", repr(args.scaling_time), "--cpu", str(args.cpu)],
                   args.json)
        if args.quick_start:
            print("\nthe README quick start in a fresh clone of HEAD (issue 25: within 60 s):",
                  flush=True)
            times = quick_start_seconds()
            print(f"  [{'met' if times['all'] <= 60.0 else 'NOT met'}] quick start "
                  f"{times['all']:.1f} s (on {os.cpu_count()} cores, load average "
                  f"{os.getloadavg()[0]:.2f})")
        if args.sweep:
            print(f"\nbench_sweep.py --executors {args.sweep} --runs {args.sweep_runs}:",
                  flush=True)
            subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_sweep.py"),
                            "--executors", args.sweep, "--runs", str(args.sweep_runs)],
                           check=True)
        return None
    if args.quick_start or args.sweep:
        parser.error("--quick-start and --sweep go with --path both")
    if args.repeats < 1 or args.stop_time <= 0:
        parser.error("--repeats must be >= 1 and --stop-time > 0")
    if args.scaling_time <= T_GRASP:
        parser.error(f"--scaling-time must be > {T_GRASP:g} s (the grasp time)")
    if args.cpu >= 0:
        try:
            os.sched_setaffinity(0, {args.cpu})
        except (AttributeError, OSError) as exc:
            parser.error(f"--cpu {args.cpu}: cannot pin to that core ({exc})")

    figures: dict = {"machine": machine(), "pinned_cpu": args.cpu, "repeats": args.repeats,
                     "stop_time_s": args.stop_time, "step_size_s": 1e-3}
    print("machine:", ", ".join(f"{k} {v}" for k, v in figures["machine"].items()))
    with tempfile.TemporaryDirectory(prefix="bench_cosim_") as tmp:
        tmp = Path(tmp)
        real = tmp / "real"
        t_build, _ = timed(lambda: build_fmus.build_all(real, pure=args.path == "pure",
                                                        say=print))
        floors = {f: floor_fmus.build_floor(real, tmp / f"floor_{f}", f)
                  for f in floor_fmus.FLAVOURS}
        print(f"built the five FMUs in {t_build:.2f} s, and their trivial twins")
        package, closed_loop = bundled_math(real / "DualArmRobot.fmu", tmp / "unzipped")
        if package.math_path() != args.path:
            raise SystemExit(f"the math is {package.math_path()}, not {args.path}")
        simulate_monolithic = closed_loop.simulate
        figures.update(path=args.path, build_s=t_build)
        if args.path == "compiled":
            figures["compile_s"] = compile_seconds(tmp / "compile")

        # warm-up: first imports of the FMUs' Python code, page cache
        cosim_wall(real, 0.1)
        for d in floors.values():
            cosim_wall(d, 0.1)

        walls: dict[str, list] = {"cosim": [], "cosim_child": [], "monolithic": [],
                                  **{f"floor_{f}": [] for f in floors}}
        for r in range(args.repeats):
            walls["cosim"].append(cosim_wall(real, args.stop_time)[0])
            walls["cosim_child"].append(cosim_wall(real, args.stop_time,
                                                   isolation="process")[0])
            for f, d in floors.items():
                walls[f"floor_{f}"].append(cosim_wall(d, args.stop_time)[0])
            wall, res = timed(lambda: simulate_monolithic("fnn-bsmc", case=2,
                                                          stop_time=args.stop_time))
            if res.status != "ok":
                raise SystemExit(f"monolithic run failed: {res.status}")
            walls["monolithic"].append(wall)
            print(f"  repeat {r + 1}/{args.repeats}: " + ", ".join(
                f"{k} {v[-1]:.3f} s" for k, v in walls.items()), flush=True)
        med = {k: statistics.median(v) for k, v in walls.items()}
        n = round(args.stop_time / 1e-3)
        figures["wall_s"] = med
        figures["wall_s_all"] = walls
        figures["per_macro_step_us"] = {k: 1e6 * v / n for k, v in med.items()}
        rtf = args.stop_time / med["cosim"]
        overhead = med["cosim"] - med["monolithic"]
        figures.update(rtf=rtf, rtf_monolithic=args.stop_time / med["monolithic"],
                       master_overhead_s=overhead,
                       beyond_floor_us=1e6 * (med["cosim"] - med["floor_glue"]) / n)

        print(f"\n{args.stop_time:g} s Case 2, h = 1 ms, FNN-BSMC (median of {args.repeats}):")
        for k, v in med.items():
            print(f"  {k:14s} {v:7.3f} s wall  {1e6 * v / n:7.1f} us/step  "
                  f"RTF {args.stop_time / v:6.1f}")
        print(f"  co-simulation overhead over monolithic: {overhead:.3f} s "
              f"({1e6 * overhead / n:.1f} us/step)")

        # Start-up of the supervised child: a one-step run, in-process against in a child.
        startup = {iso: statistics.median(cosim_wall(real, 1e-3, isolation=iso)[0]
                                          for _ in range(5 * args.repeats))
                   for iso in ("none", "process")}
        figures["one_step_run_s"] = startup
        print(f"  one-step run: {startup['none'] * 1e3:.1f} ms in-process, "
              f"{startup['process'] * 1e3:.1f} ms in a child (start-up "
              f"{(startup['process'] - startup['none']) * 1e3:+.1f} ms)")

        do_step, exchange = per_step(real, args.stop_time)
        figures["do_step_us"], figures["set_step_get_us"] = do_step, exchange
        # The same run on the glue floor: each trivial twin's doStep (the FMU glue, no math).
        floor_step, floor_exchange = per_step(floors["glue"], args.stop_time)
        figures["floor_do_step_us"] = floor_step
        figures["floor_set_step_get_us"] = floor_exchange
        print("\nper-step cost of each FMU in the real run (median, us): doStep | "
              "set + doStep + get; the same of its trivial twin (glue floor)")
        for k in do_step:
            print(f"  {k:12s} {do_step[k]:7.1f} | {exchange[k]:7.1f}    trivial "
                  f"{floor_step[k]:7.1f} | {floor_exchange[k]:7.1f}")

        print(f"\nscaling (median doStep [us] over the steps after the grasp of "
              f"{args.scaling_time:g} s runs; median of {args.repeats} runs):")
        def scaled(instance: str, overrides: dict) -> float:
            """Median over the repeats of the median doStep of ``instance`` [us]."""
            return statistics.median(
                per_step(real, args.scaling_time, overrides, T_GRASP)[0][instance]
                for _ in range(args.repeats))

        neurons = {}
        for l in (25, 100, 400):
            neurons[l] = scaled("controller", {"controller.n_neurons": l})
            print(f"  controller, n_neurons = {l:3d}: {neurons[l]:7.1f}")
        substeps = {}
        for k in (1, 2, 4, 8):
            substeps[k] = scaled("plant", {"plant.n_substeps": k})
            print(f"  plant, n_substeps = {k}:       {substeps[k]:7.1f}")
        figures["controller_do_step_us_by_neurons"] = neurons
        figures["plant_do_step_us_by_substeps"] = substeps

        print(f"\nfull {args.stop_time:g} s runs by plant.n_substeps (median of "
              f"{args.repeats}; the default is 4):")
        rtf_by_substeps = {}
        for k in (1, 2, 4):
            w = statistics.median(
                cosim_wall(real, args.stop_time, {"plant.n_substeps": k})[0]
                for _ in range(args.repeats))
            rtf_by_substeps[k] = args.stop_time / w
            print(f"  n_substeps = {k}: {w:6.3f} s wall, RTF {args.stop_time / w:5.1f}")
        figures["rtf_by_substeps"] = rtf_by_substeps

    floor = med["floor_glue"]
    targets = [
        ("RTF >= 10 (stretch 20), full run", rtf >= 10.0, f"RTF {rtf:.1f}"),
        ("co-simulation overhead <= 1.5 x glue floor", overhead <= 1.5 * floor,
         f"{overhead:.3f} s vs 1.5 x {floor:.3f} s = {1.5 * floor:.3f} s"),
        ("co-simulation <= 1.5 x monolithic", med["cosim"] <= 1.5 * med["monolithic"],
         f"{med['cosim']:.3f} s vs 1.5 x {med['monolithic']:.3f} s = "
         f"{1.5 * med['monolithic']:.3f} s (ratio {med['cosim'] / med['monolithic']:.2f})"),
        ("controller doStep <= 100 us median", do_step["controller"] <= 100.0,
         f"{do_step['controller']:.1f} us"),
    ]
    figures["targets"] = {name: {"met": met, "value": text} for name, met, text in targets}
    print("\ntargets (issue 6):")
    for name, met, text in targets:
        print(f"  [{'met' if met else 'NOT met'}] {name}: {text}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
        print(f"\nfigures written to {args.json}")


if __name__ == "__main__":
    main()
