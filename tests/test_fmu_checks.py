"""Inputs checked before use: FMU archives, Integer ranges, every system problem at once, and
metrics that say what ran (docs/bad_inputs.md).

Each bad FMU is made from a good one by one change, so the message must name that change.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import cosim
from cosim.engine.system import Connection, Instance, System, check_system, model_info

PYTHON = sys.executable


def _rewrite(src: Path, dst: Path, drop=(), rename=None) -> Path:
    """Copy the FMU ``src`` to ``dst`` without the members ``drop`` and with ``rename``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if item.filename in drop:
                continue
            data = zin.read(item.filename)
            if rename and item.filename == "modelDescription.xml":
                data = data.replace(*rename)
            zout.writestr(item.filename, data)
    return dst


@pytest.fixture(scope="module")
def bad(fmu_paths, tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("bad_fmus")
    good = fmu_paths["FnnBsmcController"]
    crc = d / "crc.fmu"
    shutil.copy(good, crc)
    data = bytearray(crc.read_bytes())
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("modelDescription.xml")
    # Flip one byte inside the stored data of the model description: its CRC no longer holds.
    offset = info.header_offset + 30 + len(info.filename) + len(info.extra) + 5
    data[offset] ^= 0xFF
    crc.write_bytes(bytes(data))
    return {
        "crc": crc,
        "nobinary": _rewrite(good, d / "nobinary.fmu",
                             drop={"binaries/linux64/FnnBsmcController.so"}),
        "identifier": _rewrite(good, d / "identifier.fmu",
                               rename=(b'modelIdentifier="FnnBsmcController"',
                                       b'modelIdentifier="Other"')),
    }


@pytest.mark.parametrize("kind, expected", [
    ("crc", "fails its CRC check"),
    ("nobinary", "has no binary for this platform: binaries/linux64/FnnBsmcController.so"),
    ("identifier", "has no binary for this platform: binaries/linux64/Other.so")])
def test_bad_archive_is_named(bad, kind, expected):
    with pytest.raises(cosim.ConfigurationError) as info:
        model_info(bad[kind])
    assert expected in str(info.value)


@pytest.mark.parametrize("kind", ["crc", "nobinary", "identifier"])
def test_bad_controller_fmu_exits_2_with_one_line(bad, fmu_dir, tmp_path, kind):
    p = subprocess.run([PYTHON, "-m", "cosim", "run", "--controller", str(bad[kind]),
                        "--fmu-dir", str(fmu_dir), "--stop-time", "0.01", "--out",
                        str(tmp_path / "out"), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr


@pytest.mark.parametrize("variable, value", [
    ("controller.n_neurons", 4294967297), ("controller.n_neurons", -2**31 - 1),
    ("disturbance.scenario", 2**31), ("plant.n_substeps", "2147483648")])
def test_integer_outside_32_bits_is_refused(fmu_dir, variable, value):
    with pytest.raises(cosim.ConfigurationError, match="outside the 32-bit range"):
        cosim.default_system(2, "fnn-bsmc", fmu_dir, {variable: value})


def test_integer_at_the_32_bit_limit_is_accepted(fmu_dir):
    s = cosim.default_system(2, "fnn-bsmc", fmu_dir, {"disturbance.noise_seed": 2**31 - 1})
    assert s.instance("disturbance").parameters["noise_seed"] == 2**31 - 1


def test_check_system_reports_every_problem(fmu_paths):
    plant, ctrl = fmu_paths["DualArmRobot"], fmu_paths["BsmcController"]
    system = System((Instance("plant", plant, {"m[9]": 1.0, "mu": "x"}),
                     Instance("controller", ctrl, {})),
                    (Connection("controller", "tau[1]", "plant", "tau[1]"),
                     Connection("controller", "nope", "plant", "tau[2]"),
                     Connection("ghost", "y", "plant", "tau[3]")),
                    ("plant",))
    with pytest.raises(cosim.ConfigurationError) as info:
        check_system(system)
    problems = info.value.problems
    assert len(problems) == 5, problems
    for text in ("plant has no parameter 'm[9]'", "plant.mu='x' is not a valid Real value",
                 "controller has no output 'nope'", "no instance named 'ghost'",
                 "step order ['plant'] is not a permutation"):
        assert any(text in p for p in problems), (text, problems)
    assert str(info.value).startswith("5 problems: ")


def test_metrics_say_what_ran(fmu_dir):
    """An override of the scenario is what ran, and the overrides are recorded."""
    r = cosim.run(case=2, stop_time=0.01, fmu_dir=fmu_dir,
                  overrides={"disturbance.scenario": 1, "plant.m[1]": 1.1})
    assert r.metrics["case"] == 1
    assert r.metrics["overrides"] == {"disturbance.scenario": 1, "plant.m[1]": 1.1}
    assert r.metrics["clock"] == "step-count" and r.metrics["controller"] == "fnn-bsmc"


def test_compare_honours_the_clock(fmu_dir):
    results = cosim.compare(case=2, stop_time=0.01, fmu_dir=fmu_dir, clock="accumulate")
    assert {r.metrics["clock"] for r in results.values()} == {"accumulate"}
