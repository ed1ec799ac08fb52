"""SSP archives (cosim/engine/ssp.py, build_fmus.build_ssp): schema, content, OSP step, libcosim.

Oracles: the normative SSP 1.0 XSDs that fmpy ships (validated with lxml, a dependency of fmpy),
fmpy's own SSD reader, the ``System`` the file was written from, and libcosim's clock after
loading the file. No new dependency.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

lxml_etree = pytest.importorskip("lxml.etree")

from cosim.engine.ssp import (NS_OMS, NS_OSP, NS_SSC, NS_SSD, NS_SSV, OMS_ANNOTATION,
                              OSP_ANNOTATION, PARAMETER_SET, SSD_NAME, write_ssp)
from cosim.engine.fmi2_instance import forget_vanished_modules
from cosim.engine.system import ConfigurationError

from cosim.robot.system import default_system

SCHEMA_DIR = Path(__import__("fmpy").__file__).parent / "ssp" / "schema"
NS = {"ssd": NS_SSD, "ssc": NS_SSC, "ssv": NS_SSV, "osp": NS_OSP, "oms": NS_OMS}
STEMS = {"case1": (1, "fnn-bsmc"), "case2": (2, "fnn-bsmc"), "case1-bsmc": (1, "bsmc"),
         "case2-bsmc": (2, "bsmc")}


@pytest.fixture(scope="session")
def ssp_files(fmu_dir, tmp_path_factory):
    """{stem: path} written by build_fmus.build_ssp from the session's FMUs."""
    import build_fmus  # loaded by conftest's fmu_paths fixture (sys.modules)

    return build_fmus.build_ssp(fmu_dir, tmp_path_factory.mktemp("ssp"))


def _ssd(path: Path):
    with zipfile.ZipFile(path) as zf:
        return lxml_etree.fromstring(zf.read(SSD_NAME))


def _bindings(root) -> dict:
    """{(component, parameter): (ssv type, value text)} of every inline binding."""
    return {(comp.get("name"), p.get("name")): (lxml_etree.QName(p[0]).localname,
                                                p[0].get("value"))
            for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
            for p in comp.findall(".//ssv:Parameter", NS)}


def _schema(name: str):
    return lxml_etree.XMLSchema(lxml_etree.parse(str(SCHEMA_DIR / name)))


def test_build_writes_the_four_archives(ssp_files, fmu_paths):
    assert sorted(ssp_files) == sorted(STEMS)
    for stem, path in ssp_files.items():
        assert path.name == f"{stem}.ssp"
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            controller = "BsmcController" if stem.endswith("bsmc") else "FnnBsmcController"
            expected = {SSD_NAME} | {f"resources/{n}.fmu" for n in
                                     ("DualArmRobot", "TrajectoryGenerator", controller,
                                      "DisturbanceSource")}
            assert names == expected
            for n in expected - {SSD_NAME, "resources/DisturbanceSource.fmu"}:
                # the FMUs themselves, byte for byte; the disturbance declares the case
                # (test_each_fmu_in_an_archive_declares_its_bindings)
                assert zf.read(n) == fmu_paths[Path(n).stem].read_bytes()


@pytest.mark.parametrize("stem", sorted(STEMS))
def test_ssd_validates_against_the_ssp_1_0_schema(ssp_files, stem):
    root = _ssd(ssp_files[stem])
    ssd_schema = _schema("SystemStructureDescription.xsd")
    assert ssd_schema.validate(root), ssd_schema.error_log
    # The inline parameter sets are lax content in the SSD schema: check them with the SSV one.
    ssv_schema = _schema("SystemStructureParameterValues.xsd")
    sets = root.findall(".//ssd:ParameterValues/ssv:ParameterSet", NS)
    assert sets, "no inline parameter set"
    for ps in sets:
        assert ssv_schema.validate(ps), ssv_schema.error_log


def test_fmpy_reads_the_archive_with_its_validating_reader(ssp_files):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp_files["case1"]), validate=True)
    elements = {e.name: e for e in ssd.system.elements}
    assert sorted(elements) == ["controller", "disturbance", "plant", "trajectory"]
    (pset,) = elements["disturbance"].parameterBindings[0].parameterValues
    assert [(p.name, p.type, p.value) for p in pset.parameters] == [("scenario", "Integer", "1")]


@pytest.mark.parametrize("stem", sorted(STEMS))
def test_ssd_is_the_system_definition(ssp_files, fmu_dir, stem):
    """Components, sources, connections and bindings equal default_system's, nothing more."""
    case, controller = STEMS[stem]
    system = default_system(case, controller, fmu_dir)
    root = _ssd(ssp_files[stem])
    comps = root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert [c.get("name") for c in comps] == [i.name for i in system.instances]
    for comp, inst in zip(comps, system.instances):
        assert comp.get("source") == f"resources/{Path(inst.fmu).name}"
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector"))
             for c in root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert conns == {(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections}
    assert len(conns) == len(system.connections) == 20 + 9
    assert _bindings(root) == {("disturbance", "scenario"): ("Integer", str(case))}


def test_osp_annotation_holds_the_step(ssp_files):
    root = _ssd(ssp_files["case2"])
    (annotation,) = root.findall("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation", NS)
    assert annotation.get("type") == OSP_ANNOTATION
    (algo,) = annotation.findall("osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert algo.get("baseStepSize") == "0.001"
    assert root.find("ssd:DefaultExperiment", NS).get("stopTime") == "8.0"


def test_omsimulator_annotation_holds_the_same_step(ssp_files):
    """OMSimulator's form (the SSD files it writes): a FixedStepMaster under the ssd:System's
    org.openmodelica annotation, with the OSP annotation's step. Not run in OMSimulator (it
    cannot be installed here; docs/other_tools.md)."""
    root = _ssd(ssp_files["case2"])
    (annotation,) = root.findall("ssd:System/ssd:Annotations/ssc:Annotation", NS)
    assert annotation.get("type") == OMS_ANNOTATION
    (master,) = annotation.findall(
        "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert dict(master.attrib) == {"description": "oms-ma", "stepSize": "0.001"}


def test_overrides_are_bound_inline_exactly(fmu_dir, tmp_path):
    """Every non-default binding is written inline, Real values round-trip bit for bit."""
    awkward = 0.1 + 0.2   # 0.30000000000000004: %.16g would lose it
    system = default_system(2, "fnn-bsmc", fmu_dir,
                            {"plant.m[1]": awkward, "controller.c1_nominal": "7.5",
                             "disturbance.noise_seed": 123, "plant.k[2]": 1e-300,
                             "controller.fuzzy": "false"})
    root = _ssd(write_ssp(system, tmp_path / "s.ssp", 1e-3))
    values = _bindings(root)
    assert float(values[("plant", "m[1]")][1]) == awkward
    assert values[("plant", "m[1]")][0] == "Real"
    assert values[("controller", "c1_nominal")] == ("Real", "7.5")
    assert values[("disturbance", "noise_seed")] == ("Integer", "123")
    assert values[("controller", "fuzzy")] == ("Boolean", "false")
    assert float(values[("plant", "k[2]")][1]) == 1e-300
    assert values[("disturbance", "scenario")] == ("Integer", "2")
    assert _schema("SystemStructureDescription.xsd").validate(root)


def _set_names(root) -> dict:
    """{component: [names of its inline parameter sets]}."""
    return {comp.get("name"): [ps.get("name") for ps in
                               comp.findall(".//ssd:ParameterValues/ssv:ParameterSet", NS)]
            for comp in root.findall("ssd:System/ssd:Elements/ssd:Component", NS)}


def test_one_parameter_set_name_for_the_whole_archive(fmu_dir, tmp_path):
    """Every component with bindings has exactly one inline set, named PARAMETER_SET, so one
    name (Ecos: --parameterSet parameters) selects every binding of the system; components
    without bindings have none."""
    system = default_system(1, "bsmc", fmu_dir, {"plant.m[1]": 1.2, "controller.switching": 1})
    root = _ssd(write_ssp(system, tmp_path / "s.ssp", 1e-3))
    assert PARAMETER_SET == "parameters"
    assert _set_names(root) == {"plant": [PARAMETER_SET], "trajectory": [],
                                "controller": [PARAMETER_SET], "disturbance": [PARAMETER_SET]}
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(tmp_path / "s.ssp"), validate=True)
    named = {(e.name, ps.name, p.name) for e in ssd.system.elements
             for b in e.parameterBindings for ps in b.parameterValues for p in ps.parameters}
    assert named == {("plant", PARAMETER_SET, "m[1]"), ("controller", PARAMETER_SET, "switching"),
                     ("disturbance", PARAMETER_SET, "scenario")}


def test_archive_is_deterministic(fmu_dir, tmp_path):
    system = default_system(1, "bsmc", fmu_dir)
    a = write_ssp(system, tmp_path / "a.ssp", 1e-3).read_bytes()
    b = write_ssp(system, tmp_path / "b.ssp", 1e-3, name="a").read_bytes()
    assert a == b


@pytest.mark.parametrize("step", [0.0, -1e-3, float("nan"), float("inf"), True, None])
def test_invalid_step_is_rejected(fmu_dir, tmp_path, step):
    with pytest.raises(ConfigurationError, match="step_size"):
        write_ssp(default_system(2, "bsmc", fmu_dir), tmp_path / "x.ssp", step)
    assert not (tmp_path / "x.ssp").exists()


@pytest.mark.parametrize("step, step_ns", [(1e-3, 1_000_000), (5e-4, 500_000)])
def test_libcosim_takes_the_step_from_the_annotation(fmu_dir, tmp_path, step, step_ns):
    """from_ssp_file with no step argument: one step advances libcosim by the annotated step."""
    execution_mod = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    path = write_ssp(default_system(2, "bsmc", fmu_dir), tmp_path / "s.ssp", step)
    execution = execution_mod.CosimExecution.from_ssp_file(str(path))
    try:
        assert sorted(s.name.decode() for s in execution.slave_infos()) == \
            ["controller", "disturbance", "plant", "trajectory"]
        assert execution.step(3)
        assert execution.status().current_time == 3 * step_ns
    finally:
        del execution
        # libcosim deleted its extracted FMUs: forget their modules (the engine does the same).
        forget_vanished_modules()



def test_ssd_text_uses_the_literal_prefixes_and_escapes_names(fmu_dir, tmp_path):
    """libcosim matches the prefixes ssd:, ssc:, ssv:, osp: literally, so the raw text (not
    only the parsed namespaces) must use them, each declared once on the root; a system name
    with markup in it comes back from lxml as the same attribute value."""
    import re

    name = 'a<b>&"c\''
    path = write_ssp(default_system(2, "bsmc", fmu_dir), tmp_path / "s.ssp", 1e-3, name=name)
    with zipfile.ZipFile(path) as zf:
        text = zf.read(SSD_NAME).decode("utf-8")
    assert text.startswith('<?xml version="1.0" encoding="UTF-8"?>\n'
                           '<ssd:SystemStructureDescription ')
    assert dict(re.findall(r'xmlns:(\w+)="([^"]*)"', text)) == NS
    assert len(re.findall(r"xmlns:", text)) == len(NS)
    assert set(re.findall(r"</?(\w+):", text)) == set(NS)
    root = lxml_etree.fromstring(text.encode("utf-8"))
    assert root.get("name") == name and root.find("ssd:System", NS).get("name") == name


# --- a host that ignores the bindings (issue 22.7) -------------------------------------------


def test_each_fmu_in_an_archive_declares_its_bindings(ssp_files, fmu_paths):
    """build_ssp writes each component's bindings into its FMU's start values (the glue runs
    with its declared starts); an FMU without bindings is the built FMU byte for byte, and a
    declaring FMU differs from it in modelDescription.xml only."""
    from fmpy import read_model_description

    for stem, path in ssp_files.items():
        bound = _bindings(_ssd(path))
        with zipfile.ZipFile(path) as zf:
            for comp in _ssd(path).findall("ssd:System/ssd:Elements/ssd:Component", NS):
                fmu = zf.read(comp.get("source"))
                built = Path(fmu_paths[Path(comp.get("source")).stem]).read_bytes()
                mine = {p: v for (c, p), v in bound.items() if c == comp.get("name")}
                if not mine:
                    assert fmu == built, (stem, comp.get("name"))
                    continue
                tmp = path.with_name(f"{stem}-{comp.get('name')}.fmu")
                tmp.write_bytes(fmu)
                md = read_model_description(str(tmp))
                starts = {v.name: v.start for v in md.modelVariables}
                for name, (kind, value) in mine.items():
                    assert starts[name] == value, (stem, name)
                with zipfile.ZipFile(tmp) as a, zipfile.ZipFile(Path(fmu_paths[
                        Path(comp.get("source")).stem])) as b:
                    assert a.namelist() == b.namelist()
                    for n in a.namelist():
                        if n != "modelDescription.xml":
                            assert a.read(n) == b.read(n), (stem, n)


@pytest.mark.parametrize("stem", sorted(STEMS))
def test_a_host_that_ignores_the_bindings_runs_the_archives_case(ssp_files, stem):
    """fmpy's simulate_ssp applies no inline binding: each archive still runs its own case.
    Oracle: the disturbance model itself (Case 1: none; Case 2: DisturbanceSource.evaluate at
    the end of each step, which is what simulate_ssp's rows hold under their start time)."""
    from fmpy.ssp.simulation import simulate_ssp

    from dualarm.disturbance import DisturbanceSource
    from dualarm.params import DisturbanceParams

    h = 1e-3
    rows = simulate_ssp(str(ssp_files[stem]), stop_time=0.05, step_size=h)
    tau = [rows[f"disturbance.tau_dist[{j}]"] for j in range(1, 5)]
    case = STEMS[stem][0]
    source = DisturbanceSource(DisturbanceParams(scenario=case))
    for k, t in enumerate(rows["time"]):
        expected, _ = source.evaluate(t + h)
        assert [float(c[k]) for c in tau] == [float(v) for v in expected], (stem, t)
    assert any(abs(c).max() > 0.1 for c in tau) == (case == 2)


def test_declare_starts_refuses_what_it_cannot_write(fmu_dir, tmp_path):
    """One FMU file shared by two instances with bindings, or a parameter the FMU lacks: one
    line naming it, no archive."""
    from cosim.engine.ssp import fmu_declaring

    system = default_system(1, "fnn-bsmc", fmu_dir)
    fmu = Path(fmu_dir, "DisturbanceSource.fmu").read_bytes()
    with pytest.raises(ConfigurationError, match=r"disturbance: the FMU has no parameters "
                                                 r"\['nope'\]"):
        fmu_declaring(fmu, {"nope": "1"}, "disturbance")
    from cosim.engine.system import Instance, System
    extra = Instance("disturbance2", Path(fmu_dir, "DisturbanceSource.fmu"), {"scenario": 1})
    shared = System(system.instances + (extra,), system.connections,
                    system.step_order + ("disturbance2",))
    with pytest.raises(ConfigurationError, match=r"instances \['disturbance', 'disturbance2'\]"
                                                 r" share the FMU"):
        write_ssp(shared, tmp_path / "x.ssp", 1e-3, declare_starts=True)
    assert not (tmp_path / "x.ssp").exists()
