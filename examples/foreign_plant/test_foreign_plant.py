"""Our FNN-BSMC controller in a foreign system: a tested example to copy (docs/ssp.md).

    pytest examples/foreign_plant/test_foreign_plant.py      # builds the FMUs once (plugin)

ForeignArm.fmu is a plant with other names and units than ours (torques in N·cm, angles in
degrees; ForeignArm.py), make_ssp.py connects our controller, trajectory and disturbance to
it through SSP linear transformations, and ``cosim.run_ssp`` runs the archive. The plant is
ours in disguise, so the result must be the dual-arm run's.

How close, and why: each pass through a unit (q -> degrees in the plant -> radians in the
connection, tau -> N·cm in the connection -> N m in the plant) rounds once, about one unit in
the last place. The loop with tanh switching (controller.switching=1) does not amplify that:
measured over 8 s, q agrees to 8.9e-16 rad and tau to 3.1e-12 N m, so the limits below are
1e-13 rad and 1e-9 N m (a wrong factor, a missing offset, a one-step delay or a wrong order
give differences of 1e-4 or more). With the default sign switching the rounding differences
stay below 5e-15 rad up to 2 s and then grow to about 1e-3 rad by 8 s, as a change of clock
does (README, "Measured"): the sign function turns the last bit into a different torque.
"""

import math
import sys
from pathlib import Path

import numpy as np

import cosim

sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_ssp  # noqa: E402

TANH = {"controller.switching": 1}
ORDER = ["controller", "plant"]         # the loop that the FMUs' ModelStructure leaves open


def test_our_controller_drives_the_foreign_plant(cosim_fmu_dir, tmp_path):
    archive = make_ssp.write(tmp_path / "foreign_plant.ssp", cosim_fmu_dir)
    foreign = cosim.run_ssp(archive, order=ORDER, overrides=TANH, out=tmp_path / "out",
                            plots=False)
    ours = cosim.run(case=2, controller="fnn-bsmc", overrides=TANH, fmu_dir=cosim_fmu_dir)
    assert foreign.status == ours.status == "ok"
    assert np.array_equal(foreign.time, ours.time)
    for i in make_ssp.JOINTS:
        q = foreign[f"plant.joint_angle_{i}"] * (math.pi / 180.0)
        assert np.abs(q - ours[f"plant.q[{i}]"]).max() < 1e-13
        tau = foreign[f"controller.tau[{i}]"]
        assert np.abs(tau - ours[f"controller.tau[{i}]"]).max() < 1e-9
    assert (tmp_path / "out" / "result.csv").exists()
