"""cosim.engine.host_env: the environment a non-Python FMI tool needs (LD_PRELOAD, PYTHONPATH),
and ``python -m cosim host-env`` (cosim.cli.host_env), which prints it.

The recipe itself is exercised end to end by tests/test_c_host.py (the C host runs with exactly
these values); here: what it finds for this interpreter, the messages when something is
missing, and that the module stands alone (no robot code, no numpy import).
"""

from __future__ import annotations

import importlib.util
import os
import shlex
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODULE = REPO / "cosim" / "engine" / "host_env.py"
VERSION = sysconfig.get_config_var("VERSION")


@pytest.fixture
def host_env(monkeypatch):
    """cosim/engine/host_env.py loaded on its own (a fresh module object per test)."""
    spec = importlib.util.spec_from_file_location("host_env_under_test", MODULE)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)   # dataclasses look it up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def installed():
    """cosim.engine.host_env as imported by the command (what the command tests patch)."""
    import cosim.engine.host_env as module
    return module


@pytest.fixture
def command(capsys):
    """``python -m cosim host-env ARGS`` in this process: (exit status, stdout, stderr)."""
    from cosim.cli.main import main

    def run(*args):
        code = main(["host-env", *args])
        return (code, *capsys.readouterr())
    return run


def fake_config(monkeypatch, module, **values):
    """sysconfig.get_config_var as seen by ``module``: ``values`` over the real ones."""
    real = sysconfig.get_config_var
    monkeypatch.setattr(module, "_config", lambda name: values[name] if name in values
                        else real(name))


def test_this_interpreter_is_complete(host_env):
    env = host_env.host_env()
    assert env.complete, env.problems
    assert os.path.isabs(env.libpython) and os.path.isfile(env.libpython)
    assert os.path.basename(env.libpython).startswith(f"libpython{VERSION}")
    assert ".so" in os.path.basename(env.libpython)
    assert (Path(env.pythonpath) / "numpy" / "__init__.py").is_file()
    import numpy
    assert Path(numpy.__file__).resolve().parent.parent == Path(env.pythonpath).resolve()
    assert env.lines() == [f"LD_PRELOAD={env.libpython}", f"PYTHONPATH={env.pythonpath}"]


def test_the_libpython_is_the_one_this_process_runs(host_env):
    """Where /proc/self/maps shows this process's libpython, the recipe names that file."""
    mapped = host_env._mapped_libpython()
    if mapped is None:
        pytest.skip("this interpreter has no libpython mapped (a static build)")
    assert os.path.samefile(host_env.host_env().libpython, mapped)


def test_the_command_prints_export_lines(host_env, command):
    code, out, err = command()
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert [shlex.split(line)[0] for line in lines] == ["export", "export"]
    values = dict(shlex.split(line)[1].split("=", 1) for line in lines)
    env = host_env.host_env()
    assert values == {"LD_PRELOAD": env.libpython, "PYTHONPATH": env.pythonpath}


def test_exports_quote_for_the_shell(host_env):
    env = host_env.HostEnv("/opt/my python/lib/libpython3.11.so.1.0", "/x y/site-packages")
    assert env.exports() == ["export LD_PRELOAD='/opt/my python/lib/libpython3.11.so.1.0'",
                             "export PYTHONPATH='/x y/site-packages'"]
    assert env.lines() == ["LD_PRELOAD=/opt/my python/lib/libpython3.11.so.1.0",
                           "PYTHONPATH=/x y/site-packages"]


def test_versioned_soname_first_and_debian_multiarch(host_env, monkeypatch, tmp_path):
    """Debian: the unversioned .so comes only with -dev; the soname lives in LIBDIR/MULTIARCH."""
    multiarch = tmp_path / "lib" / "x86_64-linux-gnu"
    multiarch.mkdir(parents=True)
    (multiarch / "libpython3.99.so.1.0").write_bytes(b"")
    fake_config(monkeypatch, host_env, LIBDIR=str(tmp_path / "lib"), LIBPL=None,
                MULTIARCH="x86_64-linux-gnu", INSTSONAME="libpython3.99.so.1.0",
                LDLIBRARY="libpython3.99.so", Py_ENABLE_SHARED=1, VERSION="3.99")
    assert host_env.find_libpython() == (str(multiarch / "libpython3.99.so.1.0"), None)
    (tmp_path / "lib" / "libpython3.99.so").write_bytes(b"")   # the -dev symlink
    assert host_env.find_libpython()[0] == str(multiarch / "libpython3.99.so.1.0")


def no_shared_libpython(monkeypatch, module, tmp_path):
    """``module`` sees a Python built without --enable-shared."""
    fake_config(monkeypatch, module, Py_ENABLE_SHARED=0, LDLIBRARY="libpython3.99.a",
                INSTSONAME="libpython3.99.a", LIBDIR=str(tmp_path), LIBPL=str(tmp_path),
                VERSION="3.99")
    monkeypatch.setattr(module, "_mapped_libpython", lambda: None)


def test_no_shared_libpython_is_reported(host_env, monkeypatch, tmp_path):
    no_shared_libpython(monkeypatch, host_env, tmp_path)
    env = host_env.host_env()
    assert env.libpython is None and not env.complete
    assert env.pythonpath is not None        # what was found is still printed
    assert len(env.problems) == 1
    assert "this Python has no shared libpython (built without --enable-shared)" \
        in env.problems[0] and sys.executable in env.problems[0]


def test_the_command_prints_what_was_found_and_one_line(installed, command, monkeypatch,
                                                        tmp_path):
    no_shared_libpython(monkeypatch, installed, tmp_path)
    code, out, err = command()
    assert code == 2
    pythonpath = installed.numpy_path()[0]
    assert out.splitlines() == [f"export PYTHONPATH={shlex.quote(pythonpath)}"]
    assert len(err.splitlines()) == 1 and err.startswith("python -m cosim host-env: error: ")
    assert "this Python has no shared libpython (built without --enable-shared)" in err
    assert sys.executable in err


def test_a_missing_shared_library_file_is_reported(host_env, monkeypatch, tmp_path):
    fake_config(monkeypatch, host_env, Py_ENABLE_SHARED=1, LDLIBRARY="libpython3.99.so",
                INSTSONAME="libpython3.99.so.1.0", LIBDIR=str(tmp_path), LIBPL=None,
                MULTIARCH=None, VERSION="3.99")
    monkeypatch.setattr(host_env, "_mapped_libpython", lambda: None)
    path, problem = host_env.find_libpython()
    assert path is None
    assert "was not found" in problem and str(tmp_path / "libpython3.99.so.1.0") in problem


def test_missing_numpy_is_reported(installed, command, monkeypatch):
    monkeypatch.setattr(installed, "find_spec", lambda name: None)
    code, out, err = command()
    assert code == 2 and err.startswith("python -m cosim host-env: error: ")
    assert out.startswith("export LD_PRELOAD=") and "PYTHONPATH" not in out
    assert "this Python has no numpy" in err and "pip install numpy" in err
    assert len(err.splitlines()) == 1


def test_arguments(command):
    code, out, _ = command("--help")
    assert code == 0 and out.startswith("usage: python -m cosim host-env")
    for bad in ("--bogus", "extra"):
        assert command(bad) == (2, "", "python -m cosim host-env: error: unrecognized "
                                       f"arguments: {bad}\n")


def test_the_module_stands_alone():
    """Loaded by path in an isolated interpreter it imports neither numpy nor robot code."""
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('h', {str(MODULE)!r})\n"
        "h = sys.modules['h'] = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(h)\n"
        "env = h.host_env()\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('numpy', 'fmpy', 'dualarm', 'dualarm_fmi', 'cosim', 'pythonfmu'))\n"
        "assert not bad, bad\n"
        "print(env.complete)\n")
    proc = subprocess.run([sys.executable, "-I", "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
