"""The marker torques [N m] of the user's copy (small: the plant stays well within its limits
for the short runs of the test)."""

TAU = (0.0125, -0.025, 0.0375, -0.05)
