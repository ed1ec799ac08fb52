"""Each FMU runs its own bundled code (build_fmus.py: content-tagged module names).

Two builds that differ in one line of the math, loaded into ONE interpreter, must each run
their own version: before the tags, the FMU loaded first owned the name ``dualarm`` and the
second silently ran the first one's code. A subprocess keeps the pytest process clean.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_RUN_BOTH = textwrap.dedent("""
    import json, sys, tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    out = {}
    for label, fmu in (("original", sys.argv[1]), ("modified", sys.argv[2])):
        md = read_model_description(fmu)
        folder = extract(fmu, tempfile.mkdtemp())
        s = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=label,
                      modelIdentifier=md.coSimulation.modelIdentifier)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        vr = [v.valueReference for v in md.modelVariables if v.name == "load_mass"]
        out[label] = s.getReal(vr)[0]
        out[label + "_modules"] = sorted(m for m in sys.modules if m.startswith("dualarm"))
    print(json.dumps(out))
""")


def test_two_builds_in_one_process_each_run_their_own(fmu_paths, tmp_path):
    src = tmp_path / "src"
    shutil.copytree(REPO / "fmu_sources", src / "fmu_sources",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / "build_fmus.py", src / "build_fmus.py")
    shutil.copy(REPO / "compile_math.py", src / "compile_math.py")     # compiled where it can
    disturbance = src / "fmu_sources" / "dualarm" / "disturbance.py"
    text = disturbance.read_text()
    old = "        return p.load_mass_final\n    return p.load_mass_initial\n"
    assert old in text
    disturbance.write_text(text.replace(old, "        return p.load_mass_final\n"
                                             "    return 3.0 * p.load_mass_initial\n"))
    build = subprocess.run([sys.executable, str(src / "build_fmus.py"), "--dest",
                            str(tmp_path / "fmus"), "--no-ssp"], capture_output=True,
                           text=True, timeout=600, cwd=tmp_path)
    assert build.returncode == 0, build.stderr
    modified = tmp_path / "fmus" / "DisturbanceSource.fmu"
    p = subprocess.run([sys.executable, "-c", _RUN_BOTH, str(fmu_paths["DisturbanceSource"]),
                        str(modified)], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["original"] == 0.5 and out["modified"] == 1.5   # each its own code
    # Two distinct tagged packages, and no untagged dualarm occupied by an FMU.
    tags = {m.split(".")[0] for m in out["modified_modules"] if m.startswith("dualarm_")
            and not m.startswith("dualarm_fmi")}
    assert len(tags) == 2, out["modified_modules"]
    assert "dualarm" not in out["modified_modules"]
