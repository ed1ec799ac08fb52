"""``python -m cosim ssp export``: the dual-arm system, with any controller and parameters, as
an SSP 1.0 archive that libcosim, Ecos and ``python -m cosim run --ssp`` run (docs/ssp.md).

    python -m cosim ssp export OUT.ssp [--case 1|2] [--controller NAME|PATH.fmu]
        [--set INSTANCE.VARIABLE=VALUE ...] [--step-size H] [--stop-time T] [--fmu-dir DIR]
        [--fmi 2]

The archive is written by cosim.engine.ssp.write_ssp from the system ``run`` would run
(cosim.robot.system.default_system), every binding inline.
"""

from __future__ import annotations

from pathlib import Path

from ..robot.system import CONTROLLER_CHOICES
from .common import Parser, assignment, case, positive_float


def add_parser(sub, verbosity: Parser) -> None:
    """Add ``ssp`` with its one action ``export`` to the subparsers ``sub``."""
    p = sub.add_parser("ssp", help="write the dual-arm system as an SSP archive",
                       description="SSP 1.0 archives of the dual-arm system (docs/ssp.md).")
    actions = p.add_subparsers(dest="action", parser_class=Parser)
    e = actions.add_parser("export", parents=[verbosity], error_prog=p.error_prog,
                           help="write the system with a controller and parameters",
                           description="Write the dual-arm system as an SSP 1.0 archive: "
                                       "the FMUs, their connections, every binding inline, "
                                       "the step in the OSP annotation.")
    e.add_argument("out", type=Path, metavar="OUT.ssp", help="the archive to write")
    e.add_argument("--case", type=case, default=2, help="scenario 1 or 2 (default 2)")
    e.add_argument("--controller", default=CONTROLLER_CHOICES[0],
                   help=f"{', '.join(CONTROLLER_CHOICES)} or PATH.fmu (default "
                        f"{CONTROLLER_CHOICES[0]})")
    e.add_argument("--set", type=assignment, action="append", default=[],
                   metavar="INSTANCE.VARIABLE=VALUE", help="parameter value (repeatable)")
    e.add_argument("--step-size", type=positive_float, default=1e-3,
                   help="[s], the OSP fixed step (default 1e-3)")
    e.add_argument("--stop-time", type=positive_float, default=8.0,
                   help="[s], DefaultExperiment stopTime (default 8)")
    e.add_argument("--fmu-dir", type=Path, default=None,
                   help="folder of the built FMUs (default build/fmus)")
    p.set_defaults(execute=_execute, parser=p)


def _execute(args) -> int:
    from ..engine.ssp import write_ssp
    from ..robot.system import default_system

    if args.action is None:
        args.parser.error("choose an action: export")
    system = default_system(args.case, args.controller, args.fmu_dir, dict(args.set))
    path = write_ssp(system, args.out, args.step_size, args.stop_time)
    if not args.quiet:
        print(path)
    return 0
