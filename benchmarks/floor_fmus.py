"""Trivial FMUs for the FMI floor of ``bench_cosim.py`` (benchmark helper, not a test).

For each real FMU this writes a wrapper script whose FMU has exactly the same variables (names,
types, causalities, start values) and whose ``doStep`` does nothing, and builds it with
pythonfmu. Stepping these five with the same master and the same connections as the real system
costs what FMI, pythonfmu and the master cost, and nothing else: the floor under any model.

Two flavours:

- ``glue``: the wrappers derive from this project's ``dualarm_fmi.slave.DualArmSlave`` (the same
  variable storage and the same get/set path as the real FMUs, an empty ``advance``). This is the
  floor of our FMUs.
- ``plain``: the wrappers derive from ``pythonfmu.Fmi2Slave`` directly, with pythonfmu's own
  per-variable getters and setters: the floor of a textbook pythonfmu FMU.

Built FMUs keep the real file names (``DualArmRobot.fmu``, ...) in their own folder, so that
``cosim.robot.system.default_system(fmu_dir=...)`` wires them exactly like the real ones; their model
identifiers and script stems differ (``Floor...``), as two FMUs with the same script stem cannot
share one interpreter (docs/fmi_notes.md §4: PythonFMU issue #228).
"""

from __future__ import annotations

import contextlib
import math
import io
import sys
import tempfile
from collections import OrderedDict
from pathlib import Path

from fmpy import read_model_description

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import build_fmus  # noqa: E402  (the repo's build script: its package staging and options)

FLAVOURS = ("glue", "plain")

_HEADER = '''"""Trivial {flavour} FMU with the variables of {model}: doStep does nothing (benchmark)."""
import ctypes
'''

_PLAIN = _HEADER + '''
from pythonfmu import (Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability,
                       Integer, Real)

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))   # pythonfmu 0.7 refcount (slave.py)

VARIABLES = {variables!r}
_TYPES = {{"Real": Real, "Integer": Integer, "Boolean": Boolean}}


class {cls}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {{}}
        for name, kind, causality, variability, start in VARIABLES:
            self.values[name] = start
            extra = {{}}
            if causality == "output":
                extra["initial"] = Fmi2Initial.exact
            else:
                extra["setter"] = lambda v, n=name: self.values.__setitem__(n, v)
            self.register_variable(_TYPES[kind](
                name, causality=getattr(Fmi2Causality, causality),
                variability=getattr(Fmi2Variability, variability),
                getter=lambda n=name: self.values[n], **extra))

    def do_step(self, current_time, step_size):
        return True
'''

_GLUE = _HEADER + '''
from dualarm.interface import ExtraParameter, FmuDefinition, Port
from dualarm_fmi.slave import DualArmSlave, keep_namespace

keep_namespace(globals())

_KINDS = {{"Real": float, "Integer": int, "Boolean": bool}}
DEFINITION = FmuDefinition(
    model_identifier={cls!r}, instance="floor", script="", description="floor twin",
    inputs=tuple(Port(name, size, "input", "1", start[0]) for name, size, start in {inputs!r}),
    outputs=tuple(Port(name, size, "output", "1") for name, size in {outputs!r}),
    extra=tuple(ExtraParameter(name, _KINDS[kind], start, "parameter")
                for name, kind, start in {parameters!r}))


class {cls}(DualArmSlave):
    definition = DEFINITION

    def build(self, flat):
        pass

    def start(self, t0):
        pass

    def advance(self, t, h):
        pass
'''


def _start(v):
    if v.type == "Real":
        x = float(v.start) if v.start is not None else 0.0
        # An infinite default (tau_max) as the largest double: bare pythonfmu writes a start
        # with str(), and "inf" is no xs:double. The twins' values do not matter.
        return x if math.isfinite(x) else math.copysign(sys.float_info.max, x)
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    return int(v.start) if v.start is not None else 0


def _groups(variables) -> "OrderedDict[str, list]":
    """{base name: [variables]} with ``q[1]..q[4]`` grouped under ``q``."""
    out: OrderedDict = OrderedDict()
    for v in variables:
        out.setdefault(v.name.split("[")[0], []).append(v)
    return out


def wrapper_source(fmu: Path, flavour: str) -> tuple[str, str]:
    """(class name, script text) of the trivial twin of ``fmu``."""
    md = read_model_description(str(fmu))
    cls = f"Floor{flavour.capitalize()}{md.coSimulation.modelIdentifier}"
    mv = md.modelVariables
    if flavour == "plain":
        variables = [(v.name, v.type, v.causality, v.variability, _start(v)) for v in mv]
        return cls, _PLAIN.format(flavour=flavour, model=md.modelName, cls=cls,
                                  variables=variables)
    params = [(v.name, v.type, _start(v)) for v in mv if v.causality == "parameter"]
    inputs, outputs = [], []
    for base, vs in _groups([v for v in mv if v.causality == "input"]).items():
        inputs.append((base, None if vs[0].name == base else len(vs), [_start(v) for v in vs]))
    for base, vs in _groups([v for v in mv if v.causality == "output"]).items():
        outputs.append((base, None if vs[0].name == base else len(vs)))
    return cls, _GLUE.format(flavour=flavour, model=md.modelName, cls=cls, parameters=params,
                             inputs=inputs, outputs=outputs)


def build_floor(real_fmu_dir: Path, dest: Path, flavour: str) -> Path:
    """Build the trivial twins of every FMU in ``real_fmu_dir`` into ``dest``; return dest."""
    from pythonfmu.builder import FmuBuilder

    if flavour not in FLAVOURS:
        raise ValueError(f"flavour={flavour!r} is invalid: expected one of {FLAVOURS}")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    # The builder imports each script: the glue flavour needs dualarm_fmi importable (as
    # build_fmus.build_all arranges for the real FMUs).
    if str(build_fmus.SOURCES) not in sys.path:
        sys.path.insert(0, str(build_fmus.SOURCES))
    with tempfile.TemporaryDirectory(prefix="floor_fmus_") as tmp:
        staging = Path(tmp)
        tag = "floor" + build_fmus.source_tag()
        project_files = []
        if flavour == "glue":
            (staging / "pkg").mkdir()
            project_files = build_fmus._stage(staging / "pkg", tag)[0]
            sys.path.insert(0, str(staging / "pkg"))
        for fmu in sorted(Path(real_fmu_dir).glob("*.fmu")):
            cls, text = wrapper_source(fmu, flavour)
            script = staging / cls / f"{cls.lower()}.py"
            script.parent.mkdir()
            script.write_text(text)
            wrapper = [] if flavour != "glue" else [script]   # the glue's: through a loader
            if wrapper:
                script = script.with_name(f"{cls.lower()}_{tag}.py")
                script.write_text(build_fmus.loader_text(tag, 2, wrapper[0].stem, cls))
            with contextlib.redirect_stdout(io.StringIO()):
                built = Path(FmuBuilder.build_FMU(script, dest=staging / "out",
                                                  project_files=project_files + wrapper))
            built.replace(dest / fmu.name)
    return dest
