"""The compiled math (compile_math.py): built where it can be, carried by the FMUs beside the
``.py`` files, cached, and equal to the pure-Python path bit for bit.

The oracle of the equality tests is the pure path itself: the same ``.py`` files run by
CPython (``DUALARM_PURE=1``). Results must be identical, not close: the compiled modules do the
same IEEE double operations in the same order (no fast-math, no FMA contraction; the flags are
in compile_math.py). Each run is a subprocess, because a process imports one path or the other
once. The compiled package used is the one inside a built FMU (``dualarm_<tag>``), so these
tests do not depend on how this checkout was installed.

Where this machine cannot compile (no Cython, no C compiler), the tests that need compiled
modules skip, and fail when CI=true (.ci/run provides both).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from conftest import REPO, load_build_module, missing_tool

build = load_build_module()
compile_math = build._compile_math_module()


def _require_compiler():
    reason = compile_math.unavailable()
    if reason is not None:
        missing_tool(f"the math cannot be compiled here: {reason}")


@pytest.fixture(scope="module")
def bundled(unzipped) -> tuple[Path, str]:
    """(resources folder of the unzipped plant FMU, its math package's name dualarm_<tag>)."""
    _require_compiler()
    resources = Path(unzipped["DualArmRobot"][0]) / "resources"
    name = f"dualarm_{build.source_tag()}"
    assert (resources / name).is_dir(), sorted(p.name for p in resources.iterdir())
    return resources, name


def _python(code: str, *args, env_extra: dict | None = None, path: Path | None = None):
    env = {k: v for k, v in os.environ.items() if k != "DUALARM_PURE"}
    env.update(env_extra or {})
    if path is not None:
        env["PYTHONPATH"] = str(path)
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
                       capture_output=True, text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_every_fmu_carries_the_compiled_modules_beside_their_sources(fmu_paths, unzipped):
    _require_compiler()
    for name in fmu_paths:
        package = Path(unzipped[name][0]) / "resources" / f"dualarm_{build.source_tag()}"
        for stem in compile_math.COMPILED:
            assert (package / f"{stem}.py").is_file(), (name, stem)
            assert (package / f"{stem}{compile_math.EXT_SUFFIX}").is_file(), (name, stem)


_MONOLITHIC = """
    import hashlib, importlib, json, sys
    package = importlib.import_module(sys.argv[1])
    closed_loop = importlib.import_module(sys.argv[1] + ".closed_loop")
    out = {"path": package.math_path()}
    for controller in ("fnn-bsmc", "bsmc"):
        for case in (1, 2):
            r = closed_loop.simulate(controller, case, 8.0)
            digest = hashlib.sha256()
            for name in sorted(vars(r)):
                value = getattr(r, name)
                if hasattr(value, "tobytes"):
                    digest.update(name.encode() + value.tobytes())
            out[f"{controller} {case}"] = [r.status, digest.hexdigest()]
    print(json.dumps(out))
"""


@pytest.mark.slow
def test_the_compiled_monolithic_runs_equal_the_pure_ones_bit_for_bit(bundled):
    """Both controllers, both cases, 8 s, the default sign switching: every array of the
    result (time, q, qd, qdd, tau, F, references, ...) hashed byte for byte."""
    resources, package = bundled
    compiled = _python(_MONOLITHIC, package, path=resources)
    pure = _python(_MONOLITHIC, package, path=resources, env_extra={"DUALARM_PURE": "1"})
    assert compiled.pop("path") == "compiled" and pure.pop("path") == "pure"
    assert len(compiled) == 4 and all(status == "ok" for status, _ in compiled.values())
    assert compiled == pure


@pytest.mark.slow
def test_gauss_seidel_equals_monolithic_on_the_pure_path_too():
    """The suite runs tests/test_cosim_vs_monolithic.py on the path users get (compiled where
    the build compiled); here it runs again with every module pure, FMUs and monolithic."""
    env = dict(os.environ, DUALARM_PURE="1")
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "tests/test_cosim_vs_monolithic.py", "-k", "bit_for_bit"],
                       cwd=REPO, capture_output=True, text=True, timeout=900, env=env)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "2 passed" in p.stdout, p.stdout[-1000:]


_IMPORT_PATH = """
    import importlib, json, sys
    package = importlib.import_module(sys.argv[1])
    plant = importlib.import_module(sys.argv[1] + ".plant")
    params = importlib.import_module(sys.argv[1] + ".params")
    p = plant.RobotPlant(params.RobotParams(), n_substeps=4)
    p.reset()
    p.initialize(0.0, [0.5, -0.3, 0.4, 0.2], [0.0] * 4, 1.0)
    p.step(0.0, 1e-3, [0.5, -0.3, 0.4, 0.2], [0.0] * 4, 1.0)
    print(json.dumps({"path": package.math_path(), "file": plant.__file__,
                      "out": [float(v) for v in p.output_values()]}))
"""


def test_a_host_of_another_python_falls_back_to_the_sources(bundled, tmp_path):
    """An extension named for another ABI (here cpython-39) is not an importable module for
    this interpreter: the package imports its .py files, with the same numbers."""
    resources, package = bundled
    copy = tmp_path / "resources"
    shutil.copytree(resources / package, copy / package)
    for ext in (copy / package).glob(f"*{compile_math.EXT_SUFFIX}"):
        ext.rename(ext.with_name(ext.name.replace(sys.implementation.cache_tag, "cpython-39")))
    other = _python(_IMPORT_PATH, package, path=copy)
    native = _python(_IMPORT_PATH, package, path=resources)
    assert other["path"] == "pure" and other["file"].endswith("plant.py")
    assert native["path"] == "compiled" and native["file"].endswith(compile_math.EXT_SUFFIX)
    assert other["out"] == native["out"]


def test_a_rebuild_takes_the_compiled_modules_from_the_cache(fmu_paths, tmp_path):
    """The session's FMU build compiled this tag already: staging it again compiles nothing."""
    _require_compiler()
    tag = build.source_tag()
    build._stage(tmp_path, tag)
    line = build._compile_math(tmp_path / f"dualarm_{tag}", pure=False)
    assert "from the cache" in line, line
    assert all((tmp_path / f"dualarm_{tag}" / f"{stem}{compile_math.EXT_SUFFIX}").is_file()
               for stem in compile_math.COMPILED)


def test_pure_builds_and_says_so(tmp_path, capsys):
    assert build.main(["--pure", "--no-ssp", "--dest", str(tmp_path)]) == 0
    assert "math: pure Python (--pure)" in capsys.readouterr().out
    with zipfile.ZipFile(tmp_path / "DualArmRobot.fmu") as z:
        names = z.namelist()
    assert not [n for n in names if n.startswith("resources/") and n.endswith(".so")]
    assert any(n.endswith("/dynamics.py") for n in names)


def test_the_cache_key_follows_the_sources_and_the_types(tmp_path):
    package = tmp_path / "dualarm_x"
    shutil.copytree(REPO / "fmu_sources" / "dualarm", package,
                    ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.c"))
    key = compile_math.cache_key(package)
    assert compile_math.cache_key(package) == key
    (package / "dynamics.pxd").write_text((package / "dynamics.pxd").read_text() + "\n")
    changed = compile_math.cache_key(package)
    (package / "plant.py").write_text((package / "plant.py").read_text() + "\n")
    assert len({key, changed, compile_math.cache_key(package)}) == 3


def test_the_installed_package_is_pure_python(tmp_path):
    """One compile per install: pip install . compiles nothing (the FMUs, which run the hot
    path, carry the compiled modules that build_fmus.py builds): the installed dualarm holds no
    extension module and imports its .py files.

    Asked of a fresh interpreter outside the repository, without DUALARM_PURE: in this session
    ``dualarm`` may be the source tree whatever is installed (build_fmus.py puts fmu_sources
    first on sys.path to read the interface)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "DUALARM_PURE")}
    p = subprocess.run([sys.executable, "-c", "import dualarm, json; print(json.dumps("
                        "[dualarm.__file__, dualarm.math_path()]))"], capture_output=True,
                       text=True, timeout=600, cwd=tmp_path, env=env)
    assert p.returncode == 0, p.stderr
    origin, path = json.loads(p.stdout)
    assert not sorted(Path(origin).parent.glob(f"*{compile_math.EXT_SUFFIX}")), origin
    assert path == "pure", origin


def test_a_failing_compile_falls_back_to_pure_and_says_why(tmp_path):
    """A package the compiler cannot build (here: no modules at all) gives the pure path, with
    the compiler's reason on the build's math line, and no extension is left behind."""
    _require_compiler()
    package = tmp_path / "dualarm_broken"
    package.mkdir()
    (package / "__init__.py").write_text("")
    line = build._compile_math(package, pure=False)
    assert line.startswith("math: pure Python (compiling dualarm_broken failed"), line
    assert not list(package.glob("*.so"))
    assert not (compile_math.CACHE / compile_math.cache_key(package)).exists()


_RANDOM_CALLS = """
    import hashlib, importlib, json, math, sys
    import numpy as np
    name = sys.argv[1]
    package = importlib.import_module(name)
    dynamics = importlib.import_module(name + ".dynamics")
    grasp = importlib.import_module(name + ".grasp")
    kinematics = importlib.import_module(name + ".kinematics")
    params = importlib.import_module(name + ".params")
    rng = np.random.default_rng(20261217)
    k = dynamics.constants(params.RobotParams()).values
    digest = hashlib.sha256()

    def record(fn, *args):
        try:
            out = fn(*args)
        except Exception as exc:            # the error is part of the result
            out = (type(exc).__name__, str(exc))
        digest.update(repr(out).encode())

    for _ in range(4000):
        q, qd = rng.uniform(-3, 3, 4).tolist(), rng.uniform(-8, 8, 4).tolist()
        u, guess = rng.uniform(-30, 30, 4).tolist(), rng.uniform(-200, 200, 4).tolist()
        m = float(rng.choice([0.0, 0.5, 1.0, 3.0, 40.0]))
        record(dynamics.forward_dynamics_values, k, q, qd, u, m, bool(rng.integers(2)),
               None if rng.integers(4) == 0 else guess)
        # the general case of grasp_root (A <= |c|), which the default runs never reach
        A, B, c = rng.uniform(-2, 2, 3).tolist()
        record(grasp.grasp_root, A, B, c, float(rng.uniform(0, 100)), float(rng.normal()))
        record(grasp.solve_grasp, *rng.normal(0, 5, 10).tolist(), m, 0.5, 9.81)
        x, y = rng.uniform(-1.2, 1.2, 2).tolist()
        record(kinematics.arm_inverse_kinematics, x, y, 0.15, 0.5, 0.5, 1.0, 1)
    record(dynamics.forward_dynamics_values, k, [float("inf")] * 4, [0.0] * 4, [0.0] * 4, 1.0,
           True, None)
    # The controllers' typed parts: the fuzzy gains (inputs inside, outside and on the set
    # boundaries of their universes), the sliding-mode law with each switching function, with
    # and without the M-dot term, and its errors (an overflow, a bad switching, eps = 0).
    fuzzy = importlib.import_module(name + ".fuzzy")
    sliding_mode = importlib.import_module(name + ".sliding_mode")
    fp = params.FnnBsmcParams()
    gains = fuzzy.FuzzyGainModifier(fp)
    edges = [0.0, 0.5, 1.0, -0.5, -1.0, 1.5]
    for _ in range(4000):
        e, ed = (rng.uniform(-1.5, 1.5, 2) * (fp.e_range, fp.ed_range)).tolist()
        if rng.integers(8) == 0:
            e = float(rng.choice(edges)) * fp.e_range
        record(gains.gains, e, ed)
    record(gains.gains, float("nan"), 0.0)
    for kind in ("sign", "tanh", "sat", "bad"):
        for _ in range(1000):
            v = rng.normal(0, 2, (7, 4)).tolist()
            M, Mdot = rng.uniform(0.1, 2, 6).tolist(), rng.normal(0, 1, 6).tolist()
            record(sliding_mode.sliding_mode_law, *v[:6], float(rng.uniform(0, 5)),
                   float(rng.uniform(0, 5)), np.abs(v[6]).tolist(), 1e-3, M,
                   None if rng.integers(2) else Mdot, kind, float(rng.choice([0.05, 0.0])), 1.0)
    record(sliding_mode.sliding_mode_law, [1e200] * 4, [1e200] * 4, [0.0] * 4, [0.0] * 4,
           [0.0] * 4, [0.0] * 4, 1.0, 1.0, [1.0] * 4, 1e-3, [1.0] * 6, [1.0] * 6, "sign", 0.01)
    # The network's kernels (C loops on the buffers when compiled): activations far from and
    # at the centres (down to the underflow of exp), the output W' H and the weight update,
    # for 1, 2, 25 and 60 neurons; the FNN-BSMC step chains them (the runs above).
    rbf = importlib.import_module(name + ".rbf")
    for l in (1, 2, 25, 60):
        centres = rbf.buffer(rbf.rbf_centres(l))
        z_c, z_s = (rbf.buffer(v) for v in rbf.input_normalisation(fp.z_centre, fp.z_scale))
        W = rbf.buffer(rng.normal(0, 3, 4 * l))
        for _ in range(300):
            H, z_bar = rbf.buffer(np.zeros(l)), rbf.buffer(np.zeros(12))
            Z = (rng.normal(0, 1, 12) * rng.choice([0.1, 1.0, 30.0])).tolist()
            rbf.activations_into(H, z_bar, Z, centres, z_c, z_s, float(rng.uniform(0.3, 4)))
            record(list, H)
            record(rbf.network_output, H, W)
            rbf.adapt_into(W, H, rng.normal(0, 2, 4).tolist(), float(rng.uniform(0, 1)),
                           float(rng.uniform(0, 0.1)))
            record(list, W)
        for special in (math.inf, -math.inf, math.nan, 1e308):   # libm's exp at the edges
            H = rbf.buffer(np.zeros(l))
            rbf.activations_into(H, rbf.buffer(np.zeros(12)), [special] * 12, centres, z_c, z_s,
                                 1.0)
            record(list, H)
    # The reference (typed hands' path and joint values): approach, carry and hold, with the
    # paper's constant carry speed and the quintic time scaling.
    import dataclasses
    trajectory = importlib.import_module(name + ".trajectory")
    for scaling in ("constant", "quintic"):
        tp = dataclasses.replace(params.TrajectoryParams(), time_scaling=scaling)
        reference = trajectory.Reference(tp)
        for t in rng.uniform(-0.5, tp.t_end + 1.0, 2000).tolist() + [tp.t_grasp, tp.t_end]:
            record(reference.values, t)
    # The disturbance (typed scenario-2 sinusoids and steps), with and without noise, and the
    # phase overflow of an absurd time.
    disturbance = importlib.import_module(name + ".disturbance")
    for noise in (0.0, 0.5):
        dp = dataclasses.replace(params.DisturbanceParams(), noise_std=noise)
        source = disturbance.DisturbanceSource(dp)
        for t in rng.uniform(-1.0, 9.0, 2000).tolist() + [3.0, 4.0, 5.0, 1e308]:
            record(source.values, t)
    print(json.dumps({"path": package.math_path(), "digest": digest.hexdigest()}))
"""


def test_random_calls_of_the_typed_functions_agree_bit_for_bit(bundled):
    """Beyond the runs: 4000 random states through the typed functions (forward dynamics free
    and grasped, with and without a warm start, loads up to 40 kg; the grasp solve; the
    general case of grasp_root; the inverse kinematics inside and outside the reach; an
    infinite state), the fuzzy gains, the sliding-mode law (each switching, errors included),
    the network's kernels (activations, W' H, the weight update), the reference in each
    phase and the disturbance with and without noise, every result and
    every error message hashed, compiled against pure."""
    resources, package = bundled
    compiled = _python(_RANDOM_CALLS, package, path=resources)
    pure = _python(_RANDOM_CALLS, package, path=resources, env_extra={"DUALARM_PURE": "1"})
    assert (compiled["path"], pure["path"]) == ("compiled", "pure")
    assert compiled["digest"] == pure["digest"]
