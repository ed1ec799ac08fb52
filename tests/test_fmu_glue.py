"""The FMI glue as importable packages of the source tree (fmu_sources/), and how an FMU's
bundled copies import one another under its build's tag (dualarm_fmi_core.bundle).

The source-tree runs are subprocesses with PYTHONPATH=fmu_sources, so that this session's
sys.modules (which holds the installed dualarm and the FMUs' tagged packages) proves nothing.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = REPO / "fmu_sources"

_FROM_SOURCES = textwrap.dedent("""
    import json, sys, tempfile
    import numpy as np
    import dualarm_fmi3.slave
    from dualarm_fmi3 import ControllerSlave
    from dualarm.bsmc import BsmcController
    from dualarm.interface import BSMC
    from dualarm.params import BsmcParams

    class Bsmc(ControllerSlave):
        definition = BSMC
        controller_class = BsmcController

    slave = Bsmc(instance_name="source-tree", resources=tempfile.mkdtemp())
    vr = {v.name: ref for ref, v in slave.vars.items()}
    q, qd = [0.5, 1.6, 3.1, -2.1], [0.1, -0.2, 0.3, 0.0]
    q_ref, qd_ref, qdd_ref = [0.52, 1.57, 3.14, -2.09], [0.0] * 4, [1.0, 0.0, -1.0, 0.5]
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    slave.set_float64([vr[n] for n in ("q", "qd", "q_ref", "qd_ref", "qdd_ref")],
                      q + qd + q_ref + qd_ref + qdd_ref)
    assert slave.do_step(0.0, 1e-3) is True
    tau = slave.get_float64([vr["tau"]])
    oracle = BsmcController(BsmcParams())
    oracle.reset()
    expected = oracle.step(0.0, 1e-3, *(np.array(v) for v in (q, qd, q_ref, qd_ref, qdd_ref)))
    import dualarm, dualarm_fmi_core.core, dualarm_fmi.slave
    print(json.dumps({"tau": tau, "expected": expected.tau.tolist(),
                      "files": [m.__file__ for m in (dualarm, dualarm_fmi3.slave,
                                                     dualarm_fmi_core.core,
                                                     dualarm_fmi.slave)]}))
""")


def _source_tree_python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SOURCES))
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


def test_the_fmi3_glue_imports_and_steps_from_the_source_tree():
    """``import dualarm_fmi3.slave`` works from fmu_sources/ as it stands (no build step),
    and a controller slave made there computes the torque its math object computes."""
    pytest.importorskip("pythonfmu3")
    p = _source_tree_python(_FROM_SOURCES)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["tau"] == out["expected"]          # the same call on the same inputs: exact
    assert any(v != 0.0 for v in out["tau"])
    for path in out["files"]:
        assert Path(path).resolve().is_relative_to(SOURCES), path


def test_the_glue_packages_import_each_other_by_their_real_names():
    """No source file is rewritten for the FMUs: the glue names the core and the math
    package as they are in the source tree, the math package imports itself only
    relatively (its compiled modules import through Cython, which no mapping reaches; the
    only other cimport is of the C library, libc.math),
    the core imports no FMI library or glue, and neither glue imports the other."""
    def imports(path: Path) -> set:
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split(".")[0])
        return names

    math_pxd = [ln for f in (SOURCES / "dualarm").glob("*.pxd")
                for ln in f.read_text().splitlines() if "cimport" in ln and "from " in ln]
    # relative, or Cython's own declarations of the C library (libm.pxd)
    assert math_pxd and all(ln.lstrip().startswith(("from .", "from libc.")) for ln in math_pxd), \
        math_pxd
    for path in (SOURCES / "dualarm").glob("*.py"):
        assert "dualarm" not in imports(path), path
    for path in (SOURCES / "dualarm_fmi_core").glob("*.py"):
        assert not imports(path) & {"pythonfmu", "pythonfmu3", "dualarm_fmi", "dualarm_fmi3"}, path
    assert imports(SOURCES / "dualarm_fmi_core" / "bundle.py") <= set(sys.stdlib_module_names)
    assert imports(SOURCES / "dualarm_fmi_core" / "__init__.py") == set()
    for glue, other in (("dualarm_fmi", "dualarm_fmi3"), ("dualarm_fmi3", "dualarm_fmi")):
        used = set().union(*(imports(p) for p in (SOURCES / glue).glob("*.py")))
        assert {"dualarm", "dualarm_fmi_core"} <= used and other not in used, (glue, used)


_TWO_BUILDS = textwrap.dedent("""
    import json, sys
    from pathlib import Path
    root = Path(sys.argv[1])
    sys.path.insert(0, str(root))
    import dualarm                                     # the host's own, untagged
    host_dualarm = dualarm
    classes = {}
    for tag, fmi in (("aaaa", 2), ("bbbb", 3), ("aaaa", 3)):
        bundle = __import__(f"dualarm_fmi_core_{tag}.bundle", fromlist=["load_model"])
        loader = root / f"x{fmi}_{tag}.py"
        namespace = {"__name__": loader.stem, "__file__": str(loader)}
        classes[(tag, fmi)] = bundle.load_model(namespace, tag, fmi, "wrapper", "Model")
    out = {f"{t}{f}": c.where() for (t, f), c in classes.items()}
    out["host"] = sys.modules["dualarm"] is host_dualarm
    out["untagged"] = [m for m in ("dualarm_fmi", "dualarm_fmi3", "dualarm_fmi_core")
                       if m in sys.modules]
    print(json.dumps(out))
""")


def test_each_build_imports_its_own_tagged_packages(tmp_path):
    """Two builds (tags aaaa, bbbb) and both FMI versions in one interpreter: each wrapper's
    ``import dualarm...`` and ``import dualarm_fmi...`` reach its own build's copy, also from
    inside a function called later; the host's ``dualarm`` stays in sys.modules."""
    for tag in ("aaaa", "bbbb"):
        (tmp_path / f"dualarm_{tag}").mkdir()
        (tmp_path / f"dualarm_{tag}" / "__init__.py").write_text(f"BUILD = {tag!r}\n")
        core = tmp_path / f"dualarm_fmi_core_{tag}"
        core.mkdir()
        (core / "__init__.py").write_text("")
        (core / "bundle.py").write_bytes((SOURCES / "dualarm_fmi_core" / "bundle.py").read_bytes())
        (core / "core.py").write_text("from dualarm import BUILD\n")
        for glue in ("dualarm_fmi", "dualarm_fmi3"):
            (tmp_path / f"{glue}_{tag}").mkdir()
            (tmp_path / f"{glue}_{tag}" / "__init__.py").write_text(
                f"from dualarm_fmi_core.core import BUILD\nGLUE = {glue!r}\n"
                "def keep_namespace(namespace):\n    pass\n")
    (tmp_path / "wrapper.py").write_text(textwrap.dedent("""
        from dualarm_fmi import BUILD, GLUE

        class Model:
            @staticmethod
            def where():
                import dualarm, dualarm_fmi                     # late, inside a function
                return [BUILD, GLUE, dualarm.BUILD, dualarm_fmi.GLUE]
    """))
    p = subprocess.run([sys.executable, "-c", _TWO_BUILDS, str(tmp_path)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["aaaa2"] == ["aaaa", "dualarm_fmi", "aaaa", "dualarm_fmi"]
    assert out["bbbb3"] == ["bbbb", "dualarm_fmi3", "bbbb", "dualarm_fmi3"]
    assert out["aaaa3"] == ["aaaa", "dualarm_fmi3", "aaaa", "dualarm_fmi3"]
    assert out["host"] is True and out["untagged"] == []
