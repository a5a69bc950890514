"""``binpick serve [SCENES...] [--db FILE] [--model CKPT] [--operator NAME] [--host H] [--port P]``.

Runs the labelling and inspection app (viser) in the browser. With no arguments it serves
``sample_scenes/`` with the database ``var/binpick.db`` and the default model. It binds
127.0.0.1 unless ``--host`` says otherwise, and then warns that anyone who can reach the port
can label. Hotkeys can be remapped with ``--hotkeys FILE`` (see :mod:`annotator.hotkeys`).
Candidates are sampled behind the real-depth guards (:mod:`model.guards`, as in ``binpick sample``
and ``predict``: ``--depth-min-m`` / ``--depth-max-m``, ``--roi-polygon`` /
``--roi-box-min --roi-box-max``, ``--guards.*``); each scene's guard report goes to stderr, and
the predicted approach is limited to ``--guards.max-tilt-deg``.

Every flag is checked before anything is created (:func:`check_flags`: the values, the
``--allow-origin`` URLs, ``--db`` against what is read, the files, the ``--picks`` log, the port);
a refusal is one line on stderr (exit status 2) and leaves no database, folder or file behind,
also when it comes later in the start-up (:func:`store.outputs.leave_no_database`). The lines
of the start-up (guard reports, the import) are held back until the app serves (:class:`StartupLog`).
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import tyro

from annotator.catalog import SceneEntry
from annotator.factory import SceneSampling, make_catalog, make_reader, make_scorer
from annotator.hotkeys import Hotkeys
from annotator.labels import LabelBook
from annotator.queue import ORDERS
from cli.sample import RoiArgs
from cli.scene_args import SceneArgs
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.guards import GuardConfig
from store.db.connection import OPERATOR_PATIENCE, WritePatience
from store.errors import BinpickError, ConfigError, NotFoundError
from store.operators import check_operator
from store.outputs import Output, check_outputs, leave_no_database, scene_inputs
from store.read import ReadOptions, capture_names, find_scenes
from viewer.config import AppConfig

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_SCENES = ROOT / "sample_scenes"
DEFAULT_GRIPPER = default_gripper_file()


@dataclass
class ServeArgs:
    """Label and inspect grasps in the browser."""

    scenes: tyro.conf.Positional[list[Path]] = field(default_factory=list)
    """Scene files, Ensenso file cameras or folders (default: sample_scenes/)."""
    db: Path = Path("var/binpick.db")
    """The label database (created when missing)."""
    model: Path | None = None
    """A model checkpoint folder (default: the committed default model, models/default/)."""
    no_model: bool = False
    """Show the sampler's quality instead of a CNN's score (no model is loaded)."""
    # what every browser tab starts with: --operator, --target, --order, --max-points, --models-dir
    # (viewer.config.AppConfig's own fields; --hotkeys, --guide, --write-patience-s and --picks fill in the rest)
    app: Annotated[AppConfig, tyro.conf.arg(name="")] = field(default_factory=AppConfig)
    host: str = "127.0.0.1"
    """Address to bind; anything but localhost lets others on the network label."""
    port: int = 8080
    """Port to serve on (0: any free port); a busy port is an error."""
    guide: Path | None = None
    """A markdown file with the labelling rules (what counts as feasible), shown in a Guide tab."""
    allow_origin: list[str] = field(default_factory=list)
    """More page origins allowed to connect, each http(s)://host[:port] with no path (e.g. http://cell-7:8080 behind a proxy); by default only the printed addresses."""
    gripper: Path = DEFAULT_GRIPPER
    """The gripper file (TOML or JSON)."""
    hotkeys: Path | None = None
    """A TOML file remapping the hotkeys ([hotkeys] feasible = "F", ...)."""
    write_patience_s: float = OPERATOR_PATIENCE.seconds
    """Seconds a label waits for another process's write lock (an import) before the operator is told it was not saved."""
    depth_min_m: float | None = None
    """Nearest depth (m) of the working range (default: estimated per scene, see --guards.*)."""
    depth_max_m: float | None = None
    """Farthest depth (m) of the working range (default: estimated per scene)."""
    scene: Annotated[SceneArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneArgs)
    roi: Annotated[RoiArgs, tyro.conf.OmitArgPrefixes] = field(default_factory=RoiArgs)
    guards: GuardConfig = field(default_factory=GuardConfig)
    """Real-depth guards (model.guards): the working volume, narrow and tilted candidates, approach tilt."""
    picks: Path | None = None
    """A robot pick log (JSON Lines) to import first (all or nothing, as 'binpick picks import'); its
    scenes are served (after SCENES, or alone when none are given) and the Picks tab comes first."""


def scene_entries(paths: list[Path], capture: str | int | None = None) -> list[SceneEntry]:
    """One list entry per scene (folders are searched; each capture of a multi-capture file camera
    is one, unless ``--capture`` picks one), in the order given."""
    entries: list[SceneEntry] = []
    for path in paths or [SAMPLE_SCENES]:
        if not path.exists():
            raise NotFoundError(f"{path}: no such file or folder")
        files = find_scenes(path) if path.is_dir() and not _is_file_camera(path) else [path]
        for f in files:  # every capture of a multi-capture file camera is a scene of its own
            captures = capture_names(f) if capture is None else []
            if captures:
                entries += [SceneEntry(f"{_short_name(f, path)} [{c}]", path=f, capture=c) for c in captures]
            else:
                entries.append(SceneEntry(name=_short_name(f, path), path=f))
    if not entries:
        raise ConfigError(f"no scenes found in {', '.join(map(str, paths or [SAMPLE_SCENES]))}")
    return entries


def _is_file_camera(path: Path) -> bool:
    from store.readers.ensenso import is_file_camera_folder

    return is_file_camera_folder(path)


def _short_name(file: Path, given: Path) -> str:
    try:
        return str(file.relative_to(given)) if file != given else file.name
    except ValueError:
        return file.name


def _first_read_once(reader, first):
    """``reader``, except that its first call returns ``first`` (a scene already read) instead."""
    pending = [first] if first is not None else []
    return lambda path, *capture: pending.pop() if pending else reader(path, *capture)


def _warn(message: str) -> None:
    print(f"binpick serve: {message}", file=sys.stderr)


class StartupLog:
    """``binpick serve``'s lines for stderr (``log(message)``), held back while it starts so that a
    refusal is the only line it prints; :meth:`release` prints them and lets later ones through."""

    def __init__(self) -> None:
        self._held: list[str] = []
        self._live = False
        self._lock = threading.Lock()

    def __call__(self, message: str) -> None:
        with self._lock:
            if not self._live:
                self._held.append(message)
                return
        _warn(message)

    def release(self) -> None:
        with self._lock:
            held, self._held, self._live = self._held, [], True
        for message in held:
            _warn(message)


@dataclass(frozen=True)
class CheckedFlags:
    """``binpick serve``'s flags once every one is checked (nothing is created or opened to write
    before): the app's configuration, the gripper, how scenes are read and sampled, the scenes."""

    config: AppConfig
    gripper: Gripper
    options: ReadOptions
    sampling: SceneSampling
    entries: list[SceneEntry]
    allow_origins: list[str]


def check_flags(args: ServeArgs) -> CheckedFlags:
    """Every flag checked, its files read, nothing written: a :class:`store.errors.BinpickError`
    names the first bad one (the values, ``--db`` against what is read (:mod:`store.outputs`), the
    files, the ``--picks`` log, then the port)."""
    from viewer.origins import allowed_origins
    from viewer.server import check_port

    chosen = args.app
    if chosen.order not in ORDERS:
        raise ConfigError(f"--order {chosen.order!r}: choose one of {', '.join(ORDERS)}")
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port}: expected 0..65535")
    if chosen.max_points <= 0:
        raise ConfigError(f"--max-points {chosen.max_points}: must be positive")
    if chosen.target <= 0:
        raise ConfigError(f"--target {chosen.target}: must be a positive number of labels")
    operator = check_operator(chosen.operator) if chosen.operator.strip() else ""
    if not (math.isfinite(args.write_patience_s) and args.write_patience_s > 0):
        raise ConfigError(f"--write-patience-s {args.write_patience_s}: must be a finite number of seconds > 0")
    origins = allowed_origins(args.allow_origin)
    read = [*scene_inputs(args.scenes or [SAMPLE_SCENES], search=True), args.picks, args.hotkeys, args.guide]
    check_outputs([Output("--db", args.db, "database", existing="update")], inputs=[*read, args.gripper])
    hotkeys = Hotkeys.load(args.hotkeys) if args.hotkeys else Hotkeys()
    guide = read_guide(args.guide) if args.guide else None
    gripper = Gripper.load(args.gripper)
    options = args.scene.read_options()
    entries = scene_entries(args.scenes, options.capture)
    roi = args.roi.region()  # a bad flag fails before anything is read
    sampling = SceneSampling.from_flags(args.depth_min_m, args.depth_max_m, args.guards, roi)  # as predict's
    if args.picks is not None:
        check_pick_log(args.picks)
    check_port(args.host, args.port)
    config = replace(
        chosen,
        operator=operator,
        hotkeys=hotkeys,
        guide=guide,
        picks_first=args.picks is not None,
        write_patience=WritePatience(args.write_patience_s),
    )
    return CheckedFlags(config, gripper, options, sampling, entries, origins)


def check_pick_log(path: Path) -> None:
    """``--picks``: a regular file whose every line is a pick-log line, read as ``binpick picks
    import`` reads it (:func:`store.picklog.open_pick_log`: a FIFO or device is refused unopened;
    line by line, nothing kept), else a :class:`store.errors.BinpickError` naming it."""
    from store.picklog import open_pick_log, parse_line, read_lines

    try:
        with open_pick_log(path) as fh:
            for number, line in enumerate(read_lines(fh, str(path)), start=1):
                parse_line(line, number, str(path))
    except NotFoundError as error:
        raise NotFoundError(f"--picks {error}") from None
    except BinpickError as error:  # a bad line (FILE:LINE: field: problem), or the log refused whole
        raise ConfigError(f"--picks {error}") from None


def main(argv: list[str]) -> int:
    args = tyro.cli(ServeArgs, args=argv, prog="binpick serve")
    log = StartupLog()
    checked = check_flags(args)
    gripper = checked.gripper
    max_tilt = math.radians(args.guards.max_tilt_deg) if args.guards.enabled else None
    scorer = make_scorer(gripper, args.model, use_model=not args.no_model, warn=log, max_tilt_rad=max_tilt)
    sampler = checked.sampling.sampler(gripper, warn=log)
    reader = make_reader(checked.options)
    entries = checked.entries
    first = None if args.picks is not None else _read_first(reader, entries)  # before the database exists
    with leave_no_database(args.db):  # a refusal from here on leaves no database or folder behind
        if args.picks is not None:
            entries = import_picks(args, entries if args.scenes else [], reader, sampler, gripper, log)
            first = _read_first(reader, entries)
        running, served = _start(args, checked, entries, _first_read_once(reader, first), sampler, scorer)
    log.release()
    model = scorer.version or "none (sampler quality)"
    print(f"binpick serve: {served.addresses[0]}  ({len(entries)} scene(s), db {args.db}, model {model})", flush=True)
    for address in served.addresses[1:]:
        print(f"binpick serve: also at {address}", flush=True)
    warning = exposure_warning(args.host, served.port)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    signal.signal(signal.SIGTERM, _interrupt)
    with running:  # the app, the server and the database are closed in this order
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def _read_first(reader, entries: list[SceneEntry]):
    """The first scene, read (None for an entry without a file): a bad first file fails early."""
    head = entries[0]
    return None if head.path is None else reader(head.path, head.capture)


def _start(args: ServeArgs, checked: CheckedFlags, entries: list[SceneEntry], reader, sampler, scorer):
    """Open the database, ready the first scene and start the server with the app on it; returns what
    closes them (a :class:`contextlib.ExitStack`) and the started server. A failure closes what was
    opened before it is raised."""
    from store.db import LabelStore
    from viewer.app import BinpickApp
    from viewer.server import start_server

    undo = contextlib.ExitStack()
    try:
        store = undo.enter_context(LabelStore.open(args.db))
        catalog = make_catalog(
            entries, checked.gripper, LabelBook(store), reader=reader, sampler=sampler, scorer=scorer
        )
        catalog.get(0)  # the first scene is ready before anyone connects
        served = start_server(args.host, args.port, checked.allow_origins)
        undo.callback(served.server.stop)
        undo.callback(BinpickApp(served.server, catalog, checked.config).close)
    except BaseException:
        undo.close()
        raise
    return undo, served


def import_picks(
    args: ServeArgs, entries: list[SceneEntry], reader, sampler, gripper: Gripper, log=_warn
) -> list[SceneEntry]:
    """Import ``--picks`` into ``--db`` (all or nothing: a bad line is exit status 2, nothing
    written) with the reader and sampler the app uses; returns ``entries`` followed by the scenes
    of the database's attempts that are not among them. ``log`` is told what was imported."""
    from annotator.pick_match import MatchConfig
    from annotator.picks import PickImportError, PickLogImporter
    from store.db import LabelStore

    assert args.picks is not None
    with LabelStore.open(args.db) as store:
        try:
            result = PickLogImporter(store, reader, sampler, gripper, MatchConfig()).run(args.picks)
        except PickImportError as error:  # one line: the first bad line, and how many more
            more = f" (and {len(error.errors) - 1} more bad line(s))" if len(error.errors) > 1 else ""
            raise ConfigError(f"--picks {error.errors[0]}{more}; nothing imported") from None
        records = {a.scene_id: store.scene(a.scene_id) for a in store.pick_attempts() if a.scene_id}
    log(f"{args.picks}: imported {result.imported} attempts ({result.duplicates} already present)")
    served = {(e.path.resolve(), e.capture) for e in entries if e.path is not None}
    out = list(entries)
    for record in records.values():
        key = (record.path.resolve(), record.capture)
        if key not in served and record.path.exists():
            served.add(key)
            name = record.path.name + (f" [{record.capture}]" if record.capture else "")
            out.append(SceneEntry(name, path=record.path, capture=record.capture))
    if not out:
        raise ConfigError(f"--picks {args.picks}: no attempt's scene file is found")
    return out


def read_guide(path: Path) -> str:
    """The guideline file's text (UTF-8 markdown)."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"--guide {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"--guide {path}: cannot read it as UTF-8 text ({error})") from None


def exposure_warning(host: str, port: int) -> str | None:
    """The warning printed when the app listens beyond this machine (None for localhost)."""
    from viewer.server import LOCAL_HOSTS

    if host in LOCAL_HOSTS:
        return None
    return (
        f"binpick serve: WARNING: listening on {host}: anyone who can reach port {port} can label (there is no login)"
    )


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


__all__ = ["ServeArgs", "exposure_warning", "main", "scene_entries"]
