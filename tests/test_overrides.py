"""Overrides beyond INSTANCE.VARIABLE, on the real FMUs (no simulation): ``*.VARIABLE`` on
every instance that has the parameter, the scenario parameters that must agree across
instances (dualarm.interface.SCENARIO_PARAMETERS), compare's per-controller ``NAME:`` keys,
a controller given as an unzipped FMU folder, and the build hint's command."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from cosim import ConfigurationError, MissingFmuError
from cosim.robot.system import (controller_overrides, default_system, resolve_controller,
                                  scenario_disagreements)
from cosim.engine.system import expand_wildcards, model_info, parameter_value
from dualarm.interface import SCENARIO_PARAMETERS

GRASPING = ("plant", "trajectory", "controller")


def _bound(system) -> dict:
    return {inst.name: dict(inst.parameters) for inst in system.instances}


# --- *.VARIABLE --------------------------------------------------------------------------------
def test_wildcard_sets_every_instance_that_has_the_parameter(fmu_dir):
    system = default_system(2, "fnn-bsmc", fmu_dir, {"*.t_grasp": "3"})
    for name in GRASPING:
        assert system.instance(name).parameters["t_grasp"] == 3.0
    assert system.instance("disturbance").parameters == {"scenario": 2}


def test_wildcard_binds_parameters_only(fmu_dir):
    # load_mass is a plant input, a disturbance output and the controller's nominal parameter
    bound = _bound(default_system(2, "bsmc", fmu_dir, {"*.load_mass": 0.7}))
    assert bound == {"plant": {}, "trajectory": {}, "controller": {"load_mass": 0.7},
                     "disturbance": {"scenario": 2}}


@pytest.mark.parametrize("overrides", [{"plant.t_grasp": 2.5, "*.t_grasp": 3},
                                       {"*.t_grasp": 3, "plant.t_grasp": 2.5}],
                         ids=["explicit-first", "wildcard-first"])
def test_explicit_override_wins_over_the_wildcard(fmu_dir, overrides):
    system = default_system(2, "fnn-bsmc", fmu_dir, overrides)
    assert [parameter_value(system, n, "t_grasp") for n in GRASPING] == [2.5, 3.0, 3.0]


def test_wildcard_nobody_has_is_one_line_error(fmu_dir):
    with pytest.raises(ConfigurationError) as err:
        default_system(2, "bsmc", fmu_dir, {"*.gamma": 100})
    assert str(err.value) == ("no instance has a parameter 'gamma' (*.gamma; instances: plant, "
                              "trajectory, controller, disturbance)")
    with pytest.raises(ConfigurationError, match="not of the form INSTANCE.VARIABLE"):
        default_system(2, "bsmc", fmu_dir, {"*.": 1})


def test_wildcard_value_is_checked_per_instance(fmu_dir):
    with pytest.raises(ConfigurationError, match=r"plant.t_grasp='soon' is not a valid Real"):
        default_system(2, "bsmc", fmu_dir, {"*.t_grasp": "soon"})


def test_expand_wildcards_is_generic(fmu_paths):
    infos = {"a": model_info(fmu_paths["DualArmRobot"]),
             "b": model_info(fmu_paths["DisturbanceSource"])}
    assert expand_wildcards({"*.mu": 0.3, "b.noise_std": 1}, infos) == {"b.noise_std": 1,
                                                                        "a.mu": 0.3}
    assert expand_wildcards(None, infos) == {}


# --- scenario parameters -----------------------------------------------------------------------
def test_scenario_declaration_names_instances_and_parameters_that_exist(fmu_dir):
    system = default_system(2, "fnn-bsmc", fmu_dir)
    for name, instances in SCENARIO_PARAMETERS.items():
        for inst in instances:
            info = model_info(system.instance(inst).fmu)
            assert any(v == name or v.startswith(f"{name}[") for v in info.variables), \
                (inst, name)


@pytest.mark.parametrize("controller", ["fnn-bsmc", "bsmc"])
def test_default_system_agrees(fmu_dir, controller):
    assert scenario_disagreements(default_system(2, controller, fmu_dir)) == []


def test_grasp_time_on_the_trajectory_only_is_named(fmu_dir):
    system = default_system(2, "fnn-bsmc", fmu_dir, {"trajectory.t_grasp": 3})
    assert scenario_disagreements(system) == [
        "t_grasp differs: trajectory 3, plant 2, controller 2 (set '*.t_grasp=3' to move all)"]
    moved = default_system(2, "fnn-bsmc", fmu_dir, {"*.t_grasp": 3})
    assert scenario_disagreements(moved) == []


def test_vectors_compare_elementwise_and_hint_spares_the_nominal_model(fmu_dir):
    system = default_system(2, "bsmc", fmu_dir, {"trajectory.l[2]": 0.6,
                                                  "plant.q0[4]": -2.0})
    # the controller's l[2] is its nominal model, so '*.l[2]' would be the wrong advice
    assert scenario_disagreements(system) == [
        "q0[4] differs: plant -2, trajectory -2.0943951023931953 (set '*.q0[4]=-2' to move "
        "all)",
        "l[2] differs: trajectory 0.6, plant 0.5 (set 'plant.l[2]=0.6' to match)"]


def test_the_controllers_nominal_model_may_differ(fmu_dir):
    system = default_system(2, "fnn-bsmc", fmu_dir, {
        "controller.m[1]": 2.0, "controller.l[1]": 0.55, "controller.d1": 0.25,
        "controller.load_mass": 1.0, "controller.mu": 0.3, "controller.g": 9.81})
    assert scenario_disagreements(system) == []


def test_controller_grasp_time_must_agree(fmu_dir):
    system = default_system(2, "bsmc", fmu_dir, {"controller.t_grasp": 2.5})
    assert scenario_disagreements(system) == [
        "t_grasp differs: controller 2.5, plant 2, trajectory 2 (set '*.t_grasp=2.5' to move "
        "all)"]


# --- compare: per-controller overrides ---------------------------------------------------------
BOTH = ("fnn-bsmc", "bsmc")


def test_plain_keys_go_to_every_controller_that_has_them(fmu_dir):
    per, notes = controller_overrides(BOTH, {"plant.m[1]": 1.2, "controller.gamma": 200,
                                             "controller.c2_nominal": 4, "*.t_grasp": 3},
                                      fmu_dir)
    assert per == {"fnn-bsmc": {"plant.m[1]": 1.2, "controller.gamma": 200,
                                "controller.c2_nominal": 4, "*.t_grasp": 3},
                   "bsmc": {"plant.m[1]": 1.2, "controller.c2_nominal": 4, "*.t_grasp": 3}}
    assert notes == ["controller.gamma is set on fnn-bsmc only (bsmc has no gamma)"]
    for name in BOTH:  # each dict is a valid default_system override
        default_system(2, name, fmu_dir, per[name])


def test_wildcard_in_compare_skips_systems_without_it(fmu_dir):
    per, notes = controller_overrides(BOTH, {"*.gamma": 50}, fmu_dir)
    assert per == {"fnn-bsmc": {"*.gamma": 50}, "bsmc": {}}
    assert notes == ["*.gamma is set on fnn-bsmc only (bsmc has no gamma)"]


def test_name_prefix_picks_one_controller_and_wins_over_plain(fmu_dir):
    per, notes = controller_overrides(BOTH, {
        "bsmc:controller.c2_nominal": 5, "controller.c2_nominal": 4,
        "FnnBsmcController:controller.gamma": 150, "bsmc:*.t_grasp": 3}, fmu_dir)
    assert per == {"fnn-bsmc": {"controller.c2_nominal": 4, "controller.gamma": 150},
                   "bsmc": {"controller.c2_nominal": 5, "*.t_grasp": 3}}
    assert notes == []


def test_name_prefix_with_a_controller_path(fmu_dir, fmu_paths):
    path = str(fmu_paths["BsmcController"])
    per, _ = controller_overrides(("fnn-bsmc", path), {"BsmcController:controller.sigma": 0.01},
                                  fmu_dir)
    assert per == {"fnn-bsmc": {}, path: {"controller.sigma": 0.01}}


@pytest.mark.parametrize("overrides, message", [
    ({"controller.nosuch": 1},
     "controller.nosuch: no compared controller has a parameter 'nosuch' (compared: "
     "fnn-bsmc, bsmc)"),
    ({"*.nosuch": 1}, "*.nosuch: no instance of any compared controller's system has a "
                      "parameter 'nosuch' (compared: fnn-bsmc, bsmc)"),
    ({"pid:controller.gamma": 1},
     "pid:controller.gamma: 'pid' is none of the compared controllers (fnn-bsmc, bsmc)"),
    ({"bsmc:controller.gamma": 1}, "bsmc:controller.gamma: bsmc's controller has no "
                                   "parameter 'gamma'"),
    ({"bsmc:*.gamma": 1}, "bsmc:*.gamma: no instance of bsmc's system has a parameter "
                          "'gamma'"),
])
def test_compare_override_errors(fmu_dir, overrides, message):
    with pytest.raises(ConfigurationError) as err:
        controller_overrides(BOTH, overrides, fmu_dir)
    assert str(err.value) == message


def test_gamma_alone_on_bsmc_is_an_error(fmu_dir):
    with pytest.raises(ConfigurationError, match="no compared controller has a parameter"):
        controller_overrides(("bsmc",), {"controller.gamma": 1}, fmu_dir)


def test_run_refuses_a_name_prefix(fmu_dir):
    with pytest.raises(ConfigurationError, match="NAME: prefix picks one controller of a "
                                                 "compare; here write controller.gamma"):
        default_system(2, "fnn-bsmc", fmu_dir, {"fnn-bsmc:controller.gamma": 1})


# --- a controller as an unzipped FMU folder ----------------------------------------------------
def test_unzipped_controller_folder(fmu_dir, unzipped):
    folder = unzipped["BsmcController"][0]
    assert resolve_controller(folder, fmu_dir) == Path(folder)
    system = default_system(1, folder, fmu_dir, {"controller.c2_nominal": 2})
    assert str(system.instance("controller").fmu) == str(folder)
    assert model_info(folder).description.coSimulation.modelIdentifier == "BsmcController"
    assert scenario_disagreements(system) == []


def test_folder_without_model_description(fmu_dir, tmp_path):
    with pytest.raises(ConfigurationError) as err:
        resolve_controller(tmp_path, fmu_dir)
    assert str(err.value) == (f"controller folder {tmp_path} has no modelDescription.xml "
                              f"(give an .fmu file or the folder of an unzipped FMU)")
    with pytest.raises(ConfigurationError, match="is a folder without modelDescription.xml"):
        model_info(tmp_path)


def test_unzipped_folder_without_binary(unzipped, tmp_path):
    copy = shutil.copytree(unzipped["BsmcController"][0], tmp_path / "ctl")
    for so in (copy / "binaries").rglob("*.so"):
        so.unlink()
    with pytest.raises(ConfigurationError, match=r"ctl has no binary for this platform: "
                                                 r"binaries/linux64/BsmcController.so"):
        model_info(copy)


# --- the build hint ----------------------------------------------------------------------------
def test_build_hint_command_works_from_any_directory(tmp_path):
    dest = tmp_path / "elsewhere" / "fmus"
    with pytest.raises(MissingFmuError) as err:
        default_system(2, "fnn-bsmc", dest)
    hint = err.value.hint
    assert hint.startswith("run python build_fmus.py") and str(dest) in hint
    assert hint in str(err.value)
    command = shlex.split(hint.split("from any folder: ")[1].split("; or pass")[0])
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    subprocess.run(command + ["--no-ssp"], cwd=cwd, check=True, capture_output=True,
                   timeout=300)
    default_system(2, "fnn-bsmc", dest)
