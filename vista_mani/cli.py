"""The ``vista-mani`` command line: every command, in the order of the data flow.

Evaluate and compare::

    vista-mani eval --env VistaObjectNav-v1 --split val --agent oracle --episodes 100 --workers 2 \\
        --out runs/oracle-val [--preset cow] [--seed 0] [--resume] [--video] [--agent-opt k=v ...] \\
        [--episodes-file FILE] [--shard I/N] [--backend local|ray] [--episode-timeout S] \\
        [--batch-size N] ...
    vista-mani merge runs/oracle-val runs/oracle-val-0of2 runs/oracle-val-1of2
    vista-mani report runs/oracle-val runs/random-val --out docs/report.md
    vista-mani report runs/oracle-val runs/random-val --out report.html [--gallery 60]
    vista-mani agents list

Episode data sets (``vista_mani.envs.episodes``)::

    vista-mani datasets generate [--task objectnav|langobjectnav|r2r] [--splits val mini] [--root DIR]
    vista-mani datasets verify [--task objectnav|langobjectnav|r2r] [--splits val] [--root DIR]
    vista-mani datasets stats [--task objectnav|langobjectnav|r2r|all] [--out docs/datasets]

Offline pipelines (``vista_mani.offline``: model data -> training -> ``vista_mani/data/models/``)::

    vista-mani data cooccurrence | data localizer | data semantic | data imagine | data verifier
    vista-mani train localizer | train semantic | train colors | train imagination | train paf | train ais | train reasoner
    vista-mani train route-parser | train verifier

Results pages (``vista_mani.eval.pages``; they run their own evaluations, resumable)::

    vista-mani results baselines | results vista | results localizer | results imagination

``data``, ``train`` and ``results`` subcommands are listed in :data:`DATA_COMMANDS`,
:data:`TRAIN_COMMANDS` and :data:`RESULTS_COMMANDS`; their modules are imported only when used.

Exit status: 0 on success, 1 when a run or check fails, 2 for bad input (the message names the
option, file or field and the value; nothing is half written).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from vista_mani.cli_commands import (  # noqa: F401  (re-exported)
    DATA_COMMANDS,
    RESULTS_COMMANDS,
    TRAIN_COMMANDS,
    LazyCommand,
)

EXIT_FAIL = 1
EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """A usage error is one line on stderr (exit 2), naming the argument and the value."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show defaults, but not the uninformative ones (None, False, empty lists)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        d = action.default
        if d is None or d is False or d == [] or d is argparse.SUPPRESS:
            return action.help or ""
        return super()._get_help_string(action) or ""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def _typed(name: str):
    """An argparse ``type``: ``vista_mani.eval.run.config.<name>`` (imported when an option is
    given, so the parser stays fast), its ``ValueError`` message shown as the error."""

    def parse(text: str):
        from vista_mani.eval.run import config

        try:
            return getattr(config, name)(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = name
    return parse


def _error(prog: str, msg: str, code: int) -> int:
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return code


# --------------------------------------------------------------------------- handlers


def cmd_eval(args: argparse.Namespace) -> int:
    early = args.backend == "ray" and args.ray_address is None and args.workers >= 1
    if early:  # Ray's daemons come up while torch, SAPIEN and the policy import
        from vista_mani.eval.ray_start import start_early

        start_early(args.workers)
    try:
        from vista_mani.eval.run.evaluate import cli

        return cli(args)
    finally:
        if early:  # stopped before the backend claimed it (bad input, nothing to run)
            from vista_mani.eval.ray_start import discard_early

            discard_early()


def cmd_merge(args: argparse.Namespace) -> int:
    from vista_mani.eval.merge import cli

    return cli(args)


REPORT_SUFFIXES = {".md": "markdown", ".html": "html", ".htm": "html"}
"""``vista-mani report --out`` suffix -> format."""


def cmd_report(args: argparse.Namespace) -> int:
    from vista_mani.eval import results as R
    from vista_mani.eval.pages.report import build_report

    prog = "vista-mani report"
    fmt = REPORT_SUFFIXES.get(os.path.splitext(args.out)[1].lower()) if args.out else "markdown"
    if fmt is None:
        msg = f"--out {args.out!r} must end in .md (Markdown) or .html (HTML)"
        return _error(prog, msg, EXIT_USAGE)
    if args.gallery is not None and (fmt != "html" or args.gallery < 0):
        msg = f"--gallery {args.gallery} needs --out FILE.html and a count >= 0"
        return _error(prog, msg, EXIT_USAGE)
    try:
        if fmt == "html":
            from vista_mani.eval.pages.html_gallery import DEFAULT_GALLERY
            from vista_mani.eval.pages.html_report import write_html_report

            gallery = DEFAULT_GALLERY if args.gallery is None else args.gallery
            out = write_html_report(args.run_dirs, args.out, title=args.title, gallery=gallery)
            print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
            return 0
        text = build_report(args.run_dirs, title=args.title)
    except R.ResultsError as e:
        return _error(prog, str(e), EXIT_USAGE)
    if args.out:
        R.atomic_write_text(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def cmd_agents_list(args: argparse.Namespace) -> int:
    from vista_mani.agents.registry import list_policies, resolve_policy

    for name, where in list_policies().items():
        flag = ""
        try:
            flag = " [privileged]" if getattr(resolve_policy(name), "privileged", False) else ""
        except Exception as e:  # a broken third-party entry point is listed, not fatal
            flag = f" [cannot load: {e}]"
        print(f"{name:<16} {where}{flag}")
    return 0


def _datasets(args: argparse.Namespace, fn_name: str) -> int:
    prog = f"vista-mani datasets {args.datasets_cmd}"
    try:
        dataset_gen = importlib.import_module("vista_mani.envs.episodes.gen.commands")
    except ImportError as e:
        return _error(prog, f"the data set generator is not available ({e})", EXIT_FAIL)
    fn = getattr(dataset_gen, fn_name, None)
    if fn is None:
        return _error(prog, f"vista_mani.envs.episodes.gen.commands has no {fn_name}()", EXIT_FAIL)
    try:
        rc = fn(args)
    except (KeyError, ValueError, FileNotFoundError) as e:
        return _error(prog, str(e), EXIT_USAGE)
    return int(rc or 0)


def cmd_datasets_generate(args: argparse.Namespace) -> int:
    return _datasets(args, "generate_cli")


def cmd_datasets_verify(args: argparse.Namespace) -> int:
    return _datasets(args, "verify_cli")


def cmd_datasets_stats(args: argparse.Namespace) -> int:
    from vista_mani.eval.pages.datasets.command import stats_cli

    try:
        return int(stats_cli(args) or 0)
    except (KeyError, ValueError, FileNotFoundError) as e:
        return _error("vista-mani datasets stats", str(e), EXIT_USAGE)


# --------------------------------------------------------------------------- parser


def _lazy_group(sub, name: str, help_: str, table: dict, argv: Sequence[str], fmt) -> None:
    g = sub.add_parser(name, help=help_, description=help_, formatter_class=fmt)
    gsub = g.add_subparsers(dest=f"{name}_cmd", metavar="SUBCOMMAND", required=True)
    chosen = argv[1] if len(argv) > 1 and argv[0] == name else None
    for key, command in table.items():
        sp = gsub.add_parser(key, help=command.help, description=command.help, formatter_class=fmt)
        if key == chosen:
            module = importlib.import_module(command.module)
            getattr(module, command.add_arguments)(sp)
            sp.set_defaults(func=getattr(module, command.run))


def _task_splits_root(parser: argparse.ArgumentParser, verb: str, root_help: str) -> None:
    """The ``--task``, ``--splits`` and ``--root`` options shared by ``datasets generate`` / ``verify``."""
    parser.add_argument(
        "--task",
        choices=("objectnav", "langobjectnav", "r2r"),
        default="objectnav",
        help="which task's data sets",
    )
    parser.add_argument(
        "--splits",
        nargs="+",
        default=None,
        metavar="SPLIT",
        help=f"splits to {verb} (default: all)",
    )
    parser.add_argument("--root", default=None, metavar="DIR", help=root_help)


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    fmt = _HelpFormatter
    p = _Parser(
        prog="vista-mani",
        description="RoboTHOR-style object-navigation benchmark on ManiSkill3/SAPIEN.",
        formatter_class=fmt,
    )
    from vista_mani import __version__

    p.add_argument("--version", action="version", version=f"vista-mani {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    e = sub.add_parser(
        "eval",
        help="evaluate a policy on an episode split",
        description="Evaluate a policy on the first N episodes of a split or of your own "
        "--episodes-file. Every argument is checked before anything runs (exit 2, one line naming "
        "it). OUT is locked for the run; OUT/run.json records the data set, code version, policy, "
        "options and weight hashes at the start, and --resume refuses to mix in records of "
        "anything else (--force overrides, recorded). Writes OUT/episodes.jsonl (a line per "
        "finished episode, fsynced), OUT/summary.json, OUT/summary.md (OUT/videos/*.mp4 with "
        "--video). --shard I/N runs every N-th episode; `vista-mani merge` joins the shards. "
        "SIGTERM or Ctrl-C stops the workers and leaves a resumable run.",
        formatter_class=fmt,
    )
    e.add_argument("--env", default="VistaObjectNav-v1", help="environment id")
    e.add_argument(
        "--split",
        default="val",
        help="episode split (objectnav: train, val, test, mini; VistaLangObjectNav-v1: uncommon, "
        "appearance, spatial, appearance_distractors, spatial_distractors, hidden, hidden_control, "
        "train_<split>, mini; VistaR2R-v1: train, val_seen, "
        "val_unseen, val_unseen_phrasing, test, mini)",
    )
    e.add_argument(
        "--agent",
        default="oracle",
        help="policy: a registered name (see `vista-mani agents list`), module.path:ClassName, "
        "or an entry point in group vista_mani.agents",
    )
    e.add_argument(
        "--agent-opt",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="policy constructor option, repeatable; converted to the constructor's type",
    )
    e.add_argument(
        "--episodes",
        type=_positive_int,
        default=None,
        metavar="N",
        help="run the first N episodes in the split's fixed order (default: all)",
    )
    e.add_argument(
        "--episode-ids",
        nargs="+",
        default=None,
        metavar="ID",
        help="run only these episodes (with --episodes: from that prefix)",
    )
    e.add_argument(
        "--workers",
        type=_nonneg_int,
        default=1,
        metavar="W",
        help="worker processes (each single-threaded, one env each); 0 = run in this process",
    )
    e.add_argument(
        "--batch-size",
        type=_positive_int,
        default=1,
        metavar="N",
        help="episodes each worker runs in lockstep (a policy with act_batch gets them in one "
        "call; records are the same as with 1); with CUDA one env of N GPU sub-scenes, else N "
        "envs; local backend only",
    )
    e.add_argument("--out", required=True, metavar="DIR", help="run directory")
    e.add_argument("--preset", default="cow", help="frozen protocol preset: cow or challenge")
    e.add_argument(
        "--seed", type=int, default=0, help="base seed; per-episode seeds derive from it and the id"
    )
    e.add_argument(
        "--resume",
        action="store_true",
        help="skip episodes already in OUT/episodes.jsonl (same run.json provenance required)",
    )
    e.add_argument(
        "--force", action="store_true", help="with --resume: go on although run.json differs"
    )
    e.add_argument(
        "--retry-errors",
        action="store_true",
        help="with --resume: run the episodes whose record is an error again (their error "
        "lines are removed from OUT/episodes.jsonl first, so nothing counts twice)",
    )
    e.add_argument(
        "--video",
        action="store_true",
        help="write OUT/videos/<episode>.mp4: RGB view + top-down map",
    )
    e.add_argument(
        "--width", type=_positive_int, default=None, help="image width (default: the preset's)"
    )
    e.add_argument(
        "--height", type=_positive_int, default=None, help="image height (default: the preset's)"
    )
    e.add_argument(
        "--dataset-root",
        default=None,
        metavar="DIR",
        help="data set root (default: the packaged data sets, or $VISTA_MANI_DATA)",
    )
    e.add_argument(
        "--episodes-file",
        default=None,
        metavar="FILE",
        help="evaluate your own episodes (jsonl or jsonl.gz in the packaged record format, "
        "docs/episode_format.md) instead of --split; every record is checked first",
    )
    e.add_argument(
        "--shard",
        type=_typed("parse_shard"),
        default=None,
        metavar="I/N",
        help="run every N-th episode of the selection, starting at the I-th (0-based); merge the "
        "N run directories with `vista-mani merge`",
    )
    e.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: worker processes on this machine; ray: Ray actors (docs/cluster.md)",
    )
    e.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: join this Ray cluster (default: start a local Ray instance)",
    )
    e.add_argument(
        "--episode-timeout",
        type=_typed("parse_timeout"),
        default=600.0,
        metavar="SECONDS",
        help="longest an episode (reset and every act/step) may take before its worker is killed "
        "and it is recorded as an error; 'none' = no limit. The default is over 3x the slowest "
        "legitimate episode recorded here (VISTA, 250 steps: 177 s on this 2-core CPU)",
    )
    e.add_argument(
        "--max-worker-rss",
        type=_typed("parse_positive"),
        default=None,
        metavar="MIB",
        help="replace a worker between episodes once its resident memory exceeds MIB "
        "(a policy that leaks memory)",
    )
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)

    m = sub.add_parser(
        "merge",
        help="merge the run directories of a sharded evaluation into one run",
        description="Merge shard run directories (--shard I/N, or --episode-ids) into OUT with a "
        "recomputed summary; refuses provenance that differs in more than the shard, a live "
        "shard, and an episode in two shards.",
        formatter_class=fmt,
    )
    m.add_argument("out", metavar="OUT", help="new (or empty) run directory")
    m.add_argument("shard_dirs", nargs="+", metavar="SHARD_DIR", help="run directories to merge")
    m.set_defaults(func=cmd_merge)

    r = sub.add_parser(
        "report",
        help="compare finished runs in one Markdown or HTML report",
        description="Build a report (overview with 95 % CIs, paired differences, per category and "
        "per split, failure taxonomy, provenance; nDTW / sDTW for route runs) from the "
        "summary.json and episodes.jsonl of each run directory. --out FILE.html writes one "
        "self-contained page that adds a gallery of top-down maps (path, start, goal, stop point, "
        "outcome, video link).",
        formatter_class=fmt,
    )
    r.add_argument(
        "run_dirs", nargs="+", metavar="RUN_DIR", help="run directories of `vista-mani eval`"
    )
    r.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="write the report to FILE (atomically) instead of printing Markdown: FILE.md for "
        "Markdown, FILE.html for the HTML page",
    )
    r.add_argument("--title", default="vista-mani results", help="report title")
    r.add_argument(
        "--gallery",
        type=int,
        default=None,
        metavar="N",
        help="HTML only: at most N episode maps in all, shared evenly among the runs; per run the "
        "failures first, then successes evenly spaced in episode order (default 60; 0: none)",
    )
    r.set_defaults(func=cmd_report)

    a = sub.add_parser(
        "agents", help="policies", description="Inspect the policy registry.", formatter_class=fmt
    )
    asub = a.add_subparsers(dest="agents_cmd", metavar="SUBCOMMAND", required=True)
    al = asub.add_parser(
        "list",
        help="list registered policies and entry points",
        description="List registered policies and those exposed through the vista_mani.agents "
        "entry-point group.",
        formatter_class=fmt,
    )
    al.set_defaults(func=cmd_agents_list)

    d = sub.add_parser(
        "datasets",
        help="episode data sets",
        description="Generate or verify the episode data sets.",
        formatter_class=fmt,
    )
    dsub = d.add_subparsers(dest="datasets_cmd", metavar="SUBCOMMAND", required=True)
    dg = dsub.add_parser(
        "generate",
        help="generate the episode data sets (deterministic)",
        description="Generate RoboTHOR-format episode data sets and their manifest.",
        formatter_class=fmt,
    )
    _task_splits_root(dg, "generate", "output root (default: the packaged data directory)")
    dg.add_argument("--workers", type=_positive_int, default=1, help="worker processes")
    dg.set_defaults(func=cmd_datasets_generate)
    dv = dsub.add_parser(
        "verify",
        help="re-check data sets against their manifest",
        description="Reload the data sets, re-validate every episode and compare hashes with the "
        "manifest.",
        formatter_class=fmt,
    )
    _task_splits_root(dv, "verify", "data set root")
    dv.set_defaults(func=cmd_datasets_verify)
    ds = dsub.add_parser(
        "stats",
        help="data set statistics, histograms and example route maps",
        description="Print per-split statistics (counts, path lengths, categories / rooms, "
        "instruction lengths, vocabulary) and write OUT/STATS.md, histograms and example maps (PNG).",
        formatter_class=fmt,
    )
    ds.add_argument(
        "--task",
        choices=("objectnav", "langobjectnav", "r2r", "all"),
        default="all",
        help="which task's data sets",
    )
    ds.add_argument("--out", default="docs/datasets", metavar="DIR", help="output directory")
    ds.add_argument(
        "--splits",
        nargs="+",
        default=None,
        metavar="SPLIT",
        help="splits to describe (default: all)",
    )
    ds.add_argument("--root", default=None, metavar="DIR", help="data set root")
    ds.add_argument(
        "--examples",
        type=_nonneg_int,
        default=10,
        metavar="N",
        help="R2R example maps (first N of val_unseen)",
    )
    ds.set_defaults(func=cmd_datasets_stats)
    _lazy_group(sub, "data", "build training data and statistics", DATA_COMMANDS, argv, fmt)
    _lazy_group(sub, "train", "train the embedded models", TRAIN_COMMANDS, argv, fmt)
    _lazy_group(
        sub, "results", "evaluate and write the results documents", RESULTS_COMMANDS, argv, fmt
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    args.argv = ["vista-mani", *argv]
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head` etc.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
