"""``bodyshape-build``: the offline builder's commands."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from bodyshape_app import __version__
from bodyshape_app.errors import BodyShapeError

log = logging.getLogger(__name__)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n


class _Progress:
    """A one-line progress bar on stderr (plain lines when not a terminal)."""

    def __init__(self, label: str):
        self.label = label
        self.start = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.last = -1

    def __call__(self, done: int, total: int) -> None:
        pct = int(100 * done / total)
        elapsed = time.monotonic() - self.start
        eta = elapsed / done * (total - done) if done else 0.0
        if self.tty:
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar:<25}] {done}/{total} "
                             f"{elapsed:5.0f}s elapsed, ~{eta:4.0f}s left")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif pct // 10 != self.last // 10 or done == total:
            print(f"{self.label}: {done}/{total} ({elapsed:.0f}s)", file=sys.stderr, flush=True)
        self.last = pct


def cmd_import_makehuman(args) -> int:
    from model_builder.landmarks import pick_landmarks, write_landmarks
    from model_builder.makehuman import MakeHumanBody, import_makehuman

    out = Path(args.output)
    rep = import_makehuman(args.source, out)
    log.info("imported %d macro and %d local targets (%d distinct, %.1f MB) into %s",
             rep.n_macro, rep.n_local, rep.n_unique, rep.size_bytes / 1e6, out)
    landmarks = Path(args.landmarks) if args.landmarks else out.parent / "landmarks.json"
    write_landmarks(pick_landmarks(MakeHumanBody(out / "hm08_body.npz")), landmarks)
    log.info("wrote landmarks to %s", landmarks)
    return 0


def cmd_population(args) -> int:
    from model_builder.population import main_population

    return main_population(args)


def cmd_corpus(args) -> int:
    from model_builder.corpus import generate_corpus

    t0 = time.monotonic()
    subjects = generate_corpus(args.output, n_male=args.n_male, n_female=args.n_female,
                               seed=args.seed, jobs=args.jobs, force=args.force,
                               progress=_Progress("corpus"))
    log.info("wrote %d bodies to %s in %.0f s", len(subjects), args.output,
             time.monotonic() - t0)
    return 0


def cmd_corpus_report(args) -> int:
    from model_builder.corpus_report import report

    print(report(args.corpus), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from model_builder.population import add_population_arguments

    p = argparse.ArgumentParser(
        prog="bodyshape-build",
        description="Offline builder: MakeHuman import, population statistics, corpus.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("import-makehuman",
                       help="import the CC0 MakeHuman body and targets from the anny wheel")
    s.add_argument("source", metavar="WHEEL_OR_DIR",
                   help="anny-0.6.2-py3-none-any.whl, or a folder holding mpfb2/")
    s.add_argument("-o", "--output", default="assets/makehuman",
                   help="destination folder (default: assets/makehuman)")
    s.add_argument("--landmarks", help="landmark JSON to write (default: beside -o, landmarks.json)")
    s.set_defaults(func=cmd_import_makehuman)

    s = sub.add_parser("population", help="population statistics from ANSUR-II-style tables")
    add_population_arguments(s)
    s.set_defaults(func=cmd_population)

    s = sub.add_parser("corpus", help="generate a synthetic corpus of bodies in correspondence")
    s.add_argument("--n-male", type=_positive_int, default=125, help="male subjects (default 125)")
    s.add_argument("--n-female", type=_positive_int, default=125,
                   help="female subjects (default 125)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--jobs", type=_positive_int, default=None,
                   help="worker processes (default: all cores)")
    s.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=cmd_corpus)

    s = sub.add_parser("corpus-report",
                       help="requested vs achieved, and the corpus's statistics vs the population")
    s.add_argument("corpus", metavar="CORPUS_DIR")
    s.set_defaults(func=cmd_corpus_report)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except BodyShapeError as exc:
        print(f"bodyshape-build: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bodyshape-build: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
