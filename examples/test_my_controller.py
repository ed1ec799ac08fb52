"""Check co-simulations of the dual-arm robot in pytest: copy this file and change it.

    pytest examples/test_my_controller.py                     # builds the FMUs once (~1 s)
    pytest examples/test_my_controller.py --cosim-fmu-dir build/fmus
    pytest examples/test_my_controller.py --cosim-controller path/to/MyController.fmu

The fixtures (cosim_run, cosim_controller) and the assert_* helpers come from the pytest plugin
cosim.testing, which is installed with the package (docs/testing.md). cosim_run(**options)
takes the keywords of cosim.run and runs each distinct set of options once per session, so
the first three tests below share one run.

The limits are the figures measured on Case 2 with the default options (Gauss-Seidel,
1 ms step), plus a stated margin of about 20 % or more, so that a real regression fails and
a change in the last digits does not.
"""

from cosim.testing import assert_ok, assert_peak_torque, assert_settles, assert_tracking

CASE2 = dict(case=2, controller="fnn-bsmc", stop_time=8.0)


def test_fnn_bsmc_tracks_the_carry(cosim_run):
    result = cosim_run(**CASE2)
    assert_ok(result)
    # Measured max |e| on [t_grasp, 8 s]: 0.0055, 0.0060, 0.0018, 0.0056 rad, at the grasp
    # transient (t = 2.03-2.09 s). One limit for all joints, 25 % above the worst.
    assert_tracking(result, max_abs_error=0.0075, window="carry")
    # After the transient, on [2.5, 8] s: 0.0048, 0.0033, 0.0017, 0.0018 rad. One limit per
    # joint (joint 1 first), each 20-45 % above its figure.
    assert_tracking(result, max_abs_error=(0.006, 0.004, 0.0025, 0.0025), window=(2.5, None))


def test_fnn_bsmc_settles_and_stays_within_torque(cosim_run):
    result = cosim_run(**CASE2)      # the same run as above: not run again
    # Settling times in the approach (band 0.005 rad): 0.365, 0.274, 0.0, 0.201 s.
    assert_settles(result, within=0.5, band=0.005, window="approach")
    # Peak |tau|: 13.4, 8.9, 10.8, 9.6 N m, all in the first 0.25 s (the 0.1 rad start error).
    assert_peak_torque(result, limit=15.0)


def test_heavier_upper_link_still_meets_the_carry_limit(cosim_run):
    # The plant's link 1 is 20 % heavier than the controller's nominal model believes.
    result = cosim_run(**CASE2, overrides={"plant.m[1]": 1.2})
    # Measured on [t_grasp, 8 s]: 0.0055, 0.0062, 0.0019, 0.0058 rad: the nominal limit holds.
    assert_tracking(result, max_abs_error=0.0075, window="carry")


def test_my_controller(cosim_run, cosim_controller):
    # Your controller FMU from --cosim-controller (or COSIM_CONTROLLER); BSMC stands in for it.
    # Over the whole 8 s of Case 2 the BSMC drifts off (max |e| 0.36 rad at t = 7.5 s, the
    # paper's point), so this checks the approach and the first second of the carry.
    result = cosim_run(case=2, controller=cosim_controller or "bsmc", stop_time=3.0)
    assert_ok(result)
    # BSMC: settling 0.591, 0.358, 0.0, 0.140 s; carry max |e| 0.0121 rad (joint 1, t = 2.84
    # s), the others <= 0.0037; peak |tau| 7.7 N m.
    assert_settles(result, within=0.75)
    assert_tracking(result, max_abs_error=0.015, window=(2.0, 3.0))
    assert_peak_torque(result, limit=9.0)
