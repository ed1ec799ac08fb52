"""Write foreign_plant.ssp: this project's FNN-BSMC controller, trajectory and disturbance
driving ForeignArm.fmu (a plant with other names and units: N·cm, degrees), connected through
SSP linear transformations. docs/ssp.md walks through it.

    python examples/foreign_plant/make_ssp.py OUT.ssp [--fmu-dir build/fmus]
    python -m cosim run --ssp OUT.ssp --order controller,plant

The SSD is written out below as a user would write it by hand (or export it from a tool):
the connections are the interesting part. Angles: the plant's degrees to the controller's
radians, factor pi/180; torques: the controller's N m to the plant's N·cm, factor 100.
"""

from __future__ import annotations

import argparse
import math
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
JOINTS = (1, 2, 3, 4)
RAD_PER_DEG = math.pi / 180.0
NCM_PER_NM = 100.0

HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"
    name="foreign_plant" version="1.0">
  <ssd:System name="foreign_plant">
    <ssd:Elements>
      <ssd:Component name="plant" source="resources/ForeignArm.fmu"/>
      <ssd:Component name="trajectory" source="resources/TrajectoryGenerator.fmu"/>
      <ssd:Component name="controller" source="resources/FnnBsmcController.fmu"/>
      <ssd:Component name="disturbance" source="resources/DisturbanceSource.fmu">
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="case">
                <ssv:Parameters>
                  <ssv:Parameter name="scenario"><ssv:Integer value="2"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
"""
TAIL = """    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="8.0">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="0.001"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def connection(src: str, out: str, dst: str, inp: str, factor: float | None = None) -> str:
    """One ssd:Connection, with a LinearTransformation when ``factor`` is given."""
    head = (f'      <ssd:Connection startElement="{src}" startConnector="{out}" '
            f'endElement="{dst}" endConnector="{inp}"')
    if factor is None:
        return head + "/>\n"
    return head + f'>\n        <ssc:LinearTransformation factor="{factor!r}"/>\n' \
                  f'      </ssd:Connection>\n'


def system_structure() -> str:
    lines = []
    for i in JOINTS:
        for signal in ("q_ref", "qd_ref", "qdd_ref"):
            lines.append(connection("trajectory", f"{signal}[{i}]", "controller",
                                    f"{signal}[{i}]"))
        lines.append(connection("plant", f"joint_angle_{i}", "controller", f"q[{i}]",
                                RAD_PER_DEG))
        lines.append(connection("plant", f"joint_rate_{i}", "controller", f"qd[{i}]",
                                RAD_PER_DEG))
        lines.append(connection("controller", f"tau[{i}]", "plant", f"motor_torque_{i}",
                                NCM_PER_NM))
        lines.append(connection("disturbance", f"tau_dist[{i}]", "plant",
                                f"external_torque_{i}", NCM_PER_NM))
    lines.append(connection("disturbance", "load_mass", "plant", "payload"))
    return HEAD + "".join(lines) + TAIL


def build_plant(dest: Path) -> Path:
    """ForeignArm.fmu built with pythonfmu into ``dest``."""
    from pythonfmu import FmuBuilder
    return Path(FmuBuilder.build_FMU(HERE / "ForeignArm.py", dest=dest))


def write(out: Path, fmu_dir: Path, plant: Path | None = None) -> Path:
    """The archive ``out``: the SSD above, ForeignArm.fmu (built next to ``out`` unless
    given) and the three FMUs of ``fmu_dir``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plant = build_plant(out.parent) if plant is None else Path(plant)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", system_structure())
        zf.write(plant, "resources/ForeignArm.fmu")
        for name in ("TrajectoryGenerator", "FnnBsmcController", "DisturbanceSource"):
            zf.write(Path(fmu_dir) / f"{name}.fmu", f"resources/{name}.fmu")
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--fmu-dir", type=Path, default=Path("build/fmus"))
    args = parser.parse_args()
    print(write(args.out, args.fmu_dir))
