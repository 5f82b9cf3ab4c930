"""The ``coefpack design`` subcommand's parser: a plugin of ``pipeline/cli.py``.

Building the parser imports nothing beyond the standard library, so every
``coefpack`` command starts without the design's numerics; they load when
``design`` runs (:mod:`.command`).
"""

from __future__ import annotations

from pathlib import Path

from coefpack.cli_args import finite_float

from . import DEFAULT_TWS_KTS


# --------------------------------------------------------------------------- #
# coefpack design
# --------------------------------------------------------------------------- #
def add_parser(sub) -> None:
    p = sub.add_parser("design", help="the next CFD runs or tunnel angles that most reduce a model's uncertainty")
    p.add_argument("pack", type=Path, help="pack folder or .zip holding the model")
    p.add_argument("--model", required=True, help="model to design runs for: foil/<name>, aero/<sail set> "
                                                "or surface/<sweep>")
    p.add_argument("--runs", type=int, required=True, help="number of new runs")
    p.add_argument("--candidates", type=Path, help="CSV of candidate cases (the model's input columns); "
                                                   "default: a grid over the validity range")
    p.add_argument("--out", type=Path, required=True, help="CSV to write the cases to (outputs empty)")
    p.add_argument("--for", dest="target", choices=("coefficients", "vmg"), default="coefficients",
                   help="what the runs should make surer: the model's coefficients (default), or the VMG "
                        "targets of --boat (foil models)")
    p.add_argument("--boat", type=Path, help="boat file whose VMG optima weigh the design (with --for vmg)")
    p.add_argument("--tws-kts", type=finite_float(0.0, 100.0, lo_open=True), nargs="+",
                   default=list(DEFAULT_TWS_KTS), metavar="TWS",
                   help="true wind speeds of the VMG optima, kts (with --for vmg; default 6 10 14)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from .command import run_design

    return run_design(args)


