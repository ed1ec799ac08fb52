"""cosim.testing: the pytest plugin for checking your own co-simulations (docs/testing.md).

Its code lives in ``cosim.robot.testing``; this is the public name, the one the plugin is
registered under and the one to import the assertions from. pytest finds the hook and the
fixtures by the names below.
"""

from .robot.testing import (Runner, assert_max_abs, assert_ok, assert_peak_torque,  # noqa: F401
                            assert_settles, assert_tracking, check_fmu_dir, cosim_controller,
                            cosim_fmu_dir, cosim_run, find_build_script, pytest_addoption,
                            tracking_error, window_mask)
from .robot.testing import __all__  # noqa: F401
