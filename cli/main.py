"""Entry point of the ``binpick`` console script.

Each subcommand lives in its own module under ``cli/`` and exposes ``main(argv: list[str]) -> int``
(parsing its own flags with tyro). Modules are imported only when their command runs, so
``binpick --help`` stays fast. A :class:`store.errors.BinpickError` anywhere becomes one line on
stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import os
import sys

# Before torch is first imported: busy-waiting OpenMP threads make convolutions 2-4x slower on a
# shared machine with few cores.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from store.errors import BinpickError, printable

#: subcommand -> (module, one-line help). Nested groups (``db init``) dispatch inside their module.
COMMANDS: dict[str, tuple[str, str]] = {
    "inspect": ("cli.inspect", "Report format, size, valid fraction, depth range and camera of scenes."),
    "sample": ("cli.sample", "Sample antipodal grasp candidates on a scene."),
    "predict": ("cli.predict", "Score a scene's candidates with the CNN and print the best 6-DoF grasps."),
    "train": ("cli.train", "Train the grasp CNN (stage 1: quality, stage 2: approach)."),
    "evaluate-sim": ("cli.evaluate_sim", "6-DoF against 4-DoF top-1 picking on held-out synthetic heaps."),
    "synth": ("cli.synth", "Generate synthetic Ensenso-like bins with ground truth."),
    "dataset": ("cli.dataset", "Turn synthetic scenes into labelled crops for both training stages."),
    "db": ("cli.db", "Database: init | stats | relink | import-labels | export-labels | label-from-ground-truth."),
    "retrain": ("cli.retrain", "Retrain stage 1 (extractor + quality head) from the database's labels."),
    "report": ("cli.report", "Failure modes of a model on the labelled candidates."),
    "export": ("cli.export", "Export labelled crops (npz) or feasible grasps (Cornell rectangles)."),
    "picks": ("cli.picks", "Robot pick logs: import | stats."),
    "serve": ("cli.serve", "Run the labelling and inspection app in the browser."),
    "bench": ("cli.bench", "Run the benchmarks and print the machine they ran on."),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: binpick COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run 'binpick COMMAND --help' for a command's flags."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"binpick: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[name][0])
        return int(module.main(rest) or 0)
    except BinpickError as error:
        print(printable(f"binpick {name}: error: {error}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `binpick db stats --json | head`: the reader left, nothing to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
