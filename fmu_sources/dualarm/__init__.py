"""Physics and control math of the FNN-BSMC dual-arm robot, free of any FMI code.

Modules: params (parameter sets), kinematics, dynamics (M, C, friction, grasp forces, the
implicit forward dynamics), plant (fixed-step integrator), trajectory (reference), disturbance
(scenarios), fuzzy, rbf, bsmc, fnn_bsmc (controllers), metrics, closed_loop (monolithic run).
The same functions serve the FMUs, the monolithic reference run and the tests.
"""

__version__ = "0.1.0"
