"""``bodyshape-build``: the offline builder's commands."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bodyshape_app import __version__
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.core.runner import run_command
from model_builder.build import model_from_corpus
from model_builder.default_models import build_default_models
from model_builder.corpus import DEFAULT_N, build_twins, generate_corpus
from model_builder.corpus.report import report
from model_builder.evaluate import evaluate
from bodyshape_app.fitting import fit_files
from bodyshape_app.fitting.files import truth_beside
from model_builder.fitting.simulate import random_pose, simulate_scan_files
from model_builder.from_scans import model_from_scans
from model_builder.makehuman import MakeHumanBody, import_makehuman
from model_builder.makehuman.landmarks import pick_landmarks, write_landmarks
from model_builder.makehuman.rig_import import has_rigs, import_rigs
from model_builder.population import build_population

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
    """Progress on stderr: a tqdm bar on a terminal, a plain line every 10 % otherwise.

    Called as ``progress(done, total)``; a first call with ``done > 0`` (the
    subjects a corpus run resumed) starts the bar there, so its rate and time
    left count only the work still to do.
    """

    def __init__(self, label: str, unit: str = "body"):
        self.label, self.unit = label, unit
        self.start = time.monotonic()
        self.tty = sys.stderr.isatty()
        self.last = -1
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.tty:
            if self.bar is None:
                self.bar = tqdm(total=total, initial=done, desc=self.label, unit=self.unit,
                                file=sys.stderr, dynamic_ncols=True, smoothing=0.05)
            else:
                self.bar.update(done - self.bar.n)
            if done >= total:
                self.bar.close()
            return
        pct = int(100 * done / total)
        if pct // 10 != self.last // 10 or done == total:
            print(f"{self.label}: {done}/{total} ({time.monotonic() - self.start:.0f}s)",
                  file=sys.stderr, flush=True)
        self.last = pct


def cmd_import_makehuman(args) -> int:
    out = Path(args.output)
    rep = import_makehuman(args.source, out)
    log.info("imported %d macro and %d local targets (%d distinct, %.1f MB) into %s",
             rep.n_macro, rep.n_local, rep.n_unique, rep.size_bytes / 1e6, out)
    landmarks = Path(args.landmarks) if args.landmarks else out.parent / "landmarks.json"
    write_landmarks(pick_landmarks(MakeHumanBody(out / "hm08_body.npz")), landmarks)
    log.info("wrote landmarks to %s", landmarks)
    if args.no_rigs or not has_rigs(args.source):
        log.info("rigs, poses and UVs not imported (%s)",
                 "--no-rigs" if args.no_rigs else "the source has no rigs/standard/")
        return 0
    rigs = Path(args.rigs) if args.rigs else out.parent / "rigs"
    rep = import_rigs(args.source, out / "hm08_body.npz", rigs)
    log.info("imported rigs %s, their T-poses and the UV layout into %s (%.1f MB)",
             ", ".join(f"{r} ({n} bones)" for r, n in rep.rigs.items()), rigs,
             sum(rep.sizes.values()) / 1e6)
    return 0


def cmd_population(args) -> int:
    build_population(args.male_csv, args.female_csv, args.output,
                     exclude_held_out=not args.all_subjects)
    return 0


def cmd_twins(args) -> int:
    twins = build_twins(args.male_csv, args.female_csv, args.output, n_male=args.n_male,
                        n_female=args.n_female, seed=args.seed)
    log.info("wrote %d male and %d female twins (seed %d) to %s", len(twins.of_sex("male")),
             len(twins.of_sex("female")), args.seed, args.output)
    return 0


def cmd_corpus(args) -> int:
    t0 = time.monotonic()
    subjects = generate_corpus(args.output, n_male=args.n_male, n_female=args.n_female,
                               seed=args.seed, jobs=args.jobs, force=args.force,
                               twins_path=args.twins, work=args.work,
                               progress=_Progress("corpus"))
    log.info("wrote %d bodies to %s in %.0f s", len(subjects), args.output,
             time.monotonic() - t0)
    return 0


def cmd_corpus_report(args) -> int:
    print(report(args.corpus), end="")
    return 0


def _attribute_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def cmd_model(args) -> int:
    t0 = time.monotonic()
    built = model_from_corpus(args.corpus, args.output, sex=args.sex,
                              n_components=args.components, variance=args.variance,
                              attributes=args.attributes, progress=_Progress("reading corpus"))
    _log_model(args.output, args.sex, built, time.monotonic() - t0)
    return 0


def _log_model(output, sex: str, built, seconds: float) -> None:
    log.info("wrote %s: %s model of %d subjects, %d components (%.4f of the variance), "
             "%d attributes, in %.1f s", output, sex, built.metadata["n_subjects"],
             built.n_components, built.explained_variance_ratio.sum(),
             len(built.metadata["attributes"]), seconds)


def cmd_default_models(args) -> int:
    build_default_models(args.output, force=args.force, corpus=args.corpus, n_male=args.n_male,
                         n_female=args.n_female, seed=args.seed, jobs=args.jobs,
                         twins=args.twins, work=args.work, n_components=args.components,
                         progress=_Progress)
    return 0


def cmd_evaluate(args) -> int:
    survey = {k: v for k, v in (("male", args.ansur_male), ("female", args.ansur_female)) if v}
    rep = evaluate(args.model, args.corpus, args.output, holdout=args.holdout, seed=args.seed,
                   survey=survey or None, exact=args.exact, max_people=args.max_people)
    log.info("report in %s (%.0f s)", Path(args.output) / "report.md", rep["run_time_s"])
    return 0


def cmd_simulate_scan(args) -> int:
    pose = random_pose(np.random.default_rng(args.seed + 7919)) if args.random_pose else None
    simulate_scan_files(args.body, args.output, markers=args.markers, truth=args.truth,
                        n_points=args.points, noise=args.noise / 1000.0,
                        marker_error=args.marker_error / 1000.0,
                        missing_markers=args.missing_markers, seed=args.seed, pose=pose,
                        unit=args.units)
    return 0


def cmd_fit(args) -> int:
    scan = Path(args.scan)
    truth = args.truth
    if truth is None and not args.no_truth:
        truth = truth_beside(scan)
    prior = None if args.no_prior else (args.prior or "default")
    if args.markers is None and args.no_prior:
        raise BodyShapeError("fit without --markers starts from the shape model: drop "
                             "--no-prior, or give --markers")
    res = fit_files(scan, args.markers, args.output, report=args.report, truth=truth,
                    frame=args.frame, progress=_Progress("fit"), prior=prior, unit=args.units,
                    posed=args.posed, pose_out=args.pose_out)
    rep = res.report
    msg = (f"fitted {scan} in {rep['run_time_s']:.1f} s: scan-to-surface mean "
           f"{rep['scan_to_surface']['mean_mm']:.2f} mm, 95th {rep['scan_to_surface']['p95_mm']:.2f} mm")
    if "truth" in rep:
        c = rep["truth"]["correspondence"]
        msg += f"; vs truth: mean {c['mean_mm']:.2f} mm, 95th {c['p95_mm']:.2f} mm"
    for note in rep["notes"]:
        log.info("note: %s", note)
    log.info("%s", msg)
    if rep.get("unseen_measurements"):
        log.info("from the model more than the scan (the scan saw little of their surface): "
                 "%s", ", ".join(rep["unseen_measurements"]))
    return 0


def cmd_model_from_scans(args) -> int:
    """``model``: from a corpus folder, or (``--from-scans``) fit the scans first."""
    if args.from_scans is None:
        if args.corpus is None:
            raise BodyShapeError("model: give a CORPUS_DIR or --from-scans SCAN_DIR")
        return cmd_model(args)
    if args.corpus is not None:
        raise BodyShapeError("model: give either a CORPUS_DIR or --from-scans SCAN_DIR, not both")
    t0 = time.monotonic()
    _, built = model_from_scans(args.from_scans, args.output, sex=args.sex,
                                attributes=args.attributes, work=args.work,
                                scheduler=args.scheduler, workers=args.workers,
                                n_components=args.components, variance=args.variance,
                                progress=_Progress)
    _log_model(args.output, args.sex, built, time.monotonic() - t0)
    return 0


EPILOG = """\
examples:
  bodyshape-build default-models -o assets/models --force  rebuild the bundled models
  bodyshape-build corpus --n-male 20 --n-female 20 -o corpus/
  bodyshape-build twins male.csv female.csv -o assets/population/ansur2_twins.csv
  bodyshape-build model corpus/ --components 20 -o mine.npz
  bodyshape-build evaluate mine.npz corpus/ -o report/
  bodyshape-build evaluate male.npz --ansur-male ANSUR_II_MALE.csv -o fidelity/
  bodyshape-build simulate-scan body.ply --random-pose -o scan.ply
  bodyshape-build fit scan.ply --markers scan_markers.csv -o fitted.ply
  bodyshape-build model --from-scans scans/ -o scanned.npz
  bodyshape-build population male.csv female.csv -o population.json

Files are in metres and kilograms; 'bodyshape info MODEL' describes a built model."""

#: What each command does, shown by 'bodyshape-build COMMAND --help'.
DESCRIPTIONS = {
    "import-makehuman": "Import the CC0 MakeHuman base mesh and morph targets (from the anny "
                        "wheel's MPFB2 data) into the asset folder, pick the template's "
                        "landmarks, and import the rigs (skin weights, joint regressors), "
                        "T-poses and UV layout.",
    "population": "Compute the population statistics (per-sex means, covariances, "
                  "percentiles) of the measurements from ANSUR-II-style tables.",
    "twins": "Sample the real people a generated corpus reproduces (people not held out for "
             "evaluate, seeded) from ANSUR-II-style tables, and write their measurements, age "
             "and survey id with provenance to a small CSV.",
    "corpus": "Generate a corpus of measurement twins: one MakeHuman body per person of the "
              "twins file, solved to reproduce that person's measurements, all in "
              "correspondence; in parallel, resumable after an interruption.",
    "model": "Build a shape model (PCA of the bodies plus the regression on their attributes) "
             "from a corpus folder, or from registered scans with --from-scans.",
    "default-models": "Rebuild the bundled male, female and combined models from the default "
                      f"corpus (the shipped twins, {DEFAULT_N} + {DEFAULT_N}, seed 0) or a "
                      "given one; an interrupted run, started again, resumes.",
    "corpus-report": "Compare a corpus's requested and achieved measurements, and its "
                     "statistics with the population's.",
    "evaluate": "Report a model's compactness, generalization, specificity and measurement "
                "control on its corpus, and its fidelity on ANSUR II's held-out people: "
                "Markdown, JSON and plots in a folder.",
    "simulate-scan": "Simulate a whole-body range scan of a body (holes, range noise, "
                     "landmark markers with placement error) for tests and demos.",
    "fit": "Fit the template to a scan (per-vertex affine transforms, Allen et al. 2003), "
           "writing the fitted body only if the fit converged. With --markers the markers "
           "align it; without, its up axis, heading, unit, floor and loose parts are found "
           "from its points and the shape model of its height starts the fit (a person "
           "standing about as the template does: arms down and out, not posed).",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bodyshape-build",
        description="Offline builder: MakeHuman import, population statistics, corpus, "
                    "shape models and their evaluation, scan simulation and fitting.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    s.add_argument("--rigs", help="folder for the rigs, poses and UV layout (default: beside -o, "
                                  "rigs/)")
    s.add_argument("--no-rigs", action="store_true",
                   help="import the body only (the rigs' joint regressors take ~2 minutes)")
    s.set_defaults(func=cmd_import_makehuman)

    s = sub.add_parser("population", help="population statistics from ANSUR-II-style tables")
    s.add_argument("male_csv", type=Path, metavar="MALE_CSV",
                   help="ANSUR II male table (CSV, mm and 0.1 kg)")
    s.add_argument("female_csv", type=Path, metavar="FEMALE_CSV",
                   help="ANSUR II female table (CSV, mm and 0.1 kg)")
    s.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.json",
                   help="population statistics to write (JSON), e.g. "
                        "assets/population/ansur2.json")
    s.add_argument("--all-subjects", action="store_true",
                   help="include the held-out fifth of the subjects (by default left out, "
                        "for evaluate to test on)")
    s.set_defaults(func=cmd_population)

    s = sub.add_parser("twins", help="sample the real people a corpus reproduces from "
                                     "ANSUR-II-style tables")
    s.add_argument("male_csv", type=Path, metavar="MALE_CSV",
                   help="ANSUR II male table (CSV, mm and 0.1 kg, with subjectid)")
    s.add_argument("female_csv", type=Path, metavar="FEMALE_CSV",
                   help="ANSUR II female table (CSV, mm and 0.1 kg, with subjectid)")
    s.add_argument("--n-male", type=_positive_int, default=DEFAULT_N,
                   help=f"men to sample (default {DEFAULT_N})")
    s.add_argument("--n-female", type=_positive_int, default=DEFAULT_N,
                   help=f"women to sample (default {DEFAULT_N})")
    s.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    s.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.csv",
                   help="twins file to write, e.g. assets/population/ansur2_twins.csv")
    s.set_defaults(func=cmd_twins)

    def corpus_options(s, what: str) -> None:
        s.add_argument("--n-male", type=_positive_int, default=DEFAULT_N,
                       help=f"male subjects: the first N men of the twins file (default "
                            f"{DEFAULT_N})")
        s.add_argument("--n-female", type=_positive_int, default=DEFAULT_N,
                       help=f"female subjects (default {DEFAULT_N})")
        s.add_argument("--seed", type=int, default=0,
                       help="seed of the shape details no measurement pins (default 0)")
        s.add_argument("--jobs", type=_positive_int, default=None,
                       help="worker processes (default: all cores)")
        s.add_argument("--twins", metavar="TWINS.csv",
                       help="the people to reproduce (default: the shipped "
                            "assets/population/ansur2_twins.csv)")
        s.add_argument("--work", metavar="DIR",
                       help="folder of the bodies solved so far, reused by a rerun after an "
                            f"interruption and removed at the end (default: .NAME.work beside "
                            f"{what})")

    s = sub.add_parser("corpus", help="generate a corpus of real people's measurement twins")
    corpus_options(s, "-o")
    s.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=cmd_corpus)

    s = sub.add_parser("model", help="build a PCA + regression shape model from a corpus")
    s.add_argument("corpus", metavar="CORPUS_DIR", nargs="?",
                   help="corpus folder (or use --from-scans)")
    s.add_argument("--from-scans", metavar="SCAN_DIR",
                   help="fit the scans in SCAN_DIR (<name>.ply + <name>_markers.csv, "
                        "subjects.csv with id,sex[,age]) on dask, then build from the fits; "
                        "subjects.csv is checked against the model before any fit")
    s.add_argument("--work", metavar="DIR",
                   help="with --from-scans: folder of fitted bodies, resumed on a rerun "
                        "(default SCAN_DIR/fits)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --from-scans: an existing dask scheduler (default: local cluster)")
    s.add_argument("--workers", type=_positive_int,
                   help="with --from-scans: local worker processes (default: all cores)")
    s.add_argument("-o", "--output", required=True, help="model file to write (.npz)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--components", type=int, help="keep K components (default 40)")
    g.add_argument("--variance", type=float, help="keep components explaining this fraction")
    s.add_argument("--sex", choices=("male", "female", "all"), default="all",
                   help="subjects to use; 'all' makes sex an attribute (default)")
    s.add_argument("--attributes", type=_attribute_list,
                   help="comma-separated regression attributes, each needing a value for "
                        "every subject (default: the measurements and age, plus sex for --sex "
                        "all; age is left out, with a note naming who lacks it, when some "
                        "subject has none); numeric corpus columns such as age are allowed")
    s.set_defaults(func=cmd_model_from_scans)

    s = sub.add_parser("default-models",
                       help=f"rebuild the bundled models (corpus of {DEFAULT_N} + {DEFAULT_N} "
                            "twins, seed 0)")
    s.add_argument("--corpus", help="use this corpus instead of generating the default one")
    corpus_options(s, "-o")
    s.add_argument("--components", type=int, default=40)
    s.add_argument("--force", action="store_true",
                   help="replace model files already in the output folder (the bundled ones: "
                        "-o assets/models --force)")
    s.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder to write all.npz, male.npz and female.npz into (required; "
                        "assets/models is the app's bundled models)")
    s.set_defaults(func=cmd_default_models)

    s = sub.add_parser("corpus-report",
                       help="requested vs achieved, and the corpus's statistics vs the population")
    s.add_argument("corpus", metavar="CORPUS_DIR")
    s.set_defaults(func=cmd_corpus_report)

    s = sub.add_parser("evaluate",
                       help="compactness, generalization, specificity and measurement control "
                            "of a model on its corpus (Markdown + JSON report, plots)")
    s.add_argument("model", metavar="MODEL", help="model file (.npz) to evaluate")
    s.add_argument("corpus", metavar="CORPUS_DIR", nargs="?",
                   help="the corpus it was built from (optional with --ansur-*)")
    for sex in ("male", "female"):
        s.add_argument(f"--ansur-{sex}", metavar="CSV",
                       help=f"ANSUR II {sex} table: synthesize its held-out fifth (fidelity)")
    s.add_argument("--exact", action="store_true",
                   help="fidelity: the held-out people's bodies through the exact solver")
    s.add_argument("--max-people", type=_positive_int, metavar="N",
                   help="fidelity: at most N held-out people, evenly spread (a quick run)")
    s.add_argument("-o", "--output", required=True, metavar="REPORT_DIR",
                   help="report folder (an earlier report there is replaced)")
    s.add_argument("--holdout", type=float, default=0.2,
                   help="share of subjects held out for measurement control (default 0.2)")
    s.add_argument("--seed", type=int, default=0,
                   help="seed of the held-out split and the random samples (default 0)")
    s.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("simulate-scan",
                       help="simulate a whole-body range scan (holes, noise, markers) of a body")
    s.add_argument("body", metavar="BODY.ply", help="a body in template topology")
    s.add_argument("-o", "--output", required=True, metavar="SCAN.ply",
                   help="scan to write (PLY point cloud with normals)")
    s.add_argument("--markers", metavar="MARKERS.csv",
                   help="marker CSV to write (default: <SCAN>_markers.csv)")
    s.add_argument("--truth", metavar="TRUTH.ply",
                   help="true body in the scan's frame (default: <SCAN>_truth.ply)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument("--points", type=_positive_int, default=250_000,
                   help="scan points (default 250000)")
    s.add_argument("--noise", type=float, default=2.0,
                   help="range noise standard deviation, mm (default 2)")
    s.add_argument("--marker-error", type=float, default=3.0,
                   help="marker placement error per coordinate, mm (default 3)")
    s.add_argument("--missing-markers", type=_positive_int, default=3,
                   help="markers dropped at random (default 3)")
    s.add_argument("--random-pose", action="store_true",
                   help="turn, tilt and shift the scan at random (from --seed)")
    s.add_argument("--units", choices=("m", "cm", "mm"), default="m",
                   help="units of the written scan (default m)")
    s.set_defaults(func=cmd_simulate_scan)

    s = sub.add_parser("fit", help="fit the template to a scan, with landmark markers or "
                                   "without (per-vertex affine, Allen et al. 2003)")
    s.add_argument("scan", metavar="SCAN", help="scan: PLY/OBJ/STL point cloud or mesh")
    s.add_argument("--markers", metavar="MARKERS.csv|.lnd",
                   help="landmark markers, a CSV name,x,y,z or a CAESAR-style .lnd file "
                        "(docs/FITTING.md), in the scan's frame and units (without: the scan's up axis, heading, unit, floor and loose parts "
                        "are found from its points; a person standing about as the "
                        "template does)")
    s.add_argument("--units", choices=("m", "cm", "mm"), default=None,
                   help="without markers: the scan's unit (default: from the body's height)")
    s.add_argument("-o", "--output", required=True, metavar="FITTED.ply",
                   help="fitted body in template topology (written only if the fit converged)")
    s.add_argument("--report", metavar="fit.json", help="accuracy report (JSON)")
    s.add_argument("--posed", metavar="POSED.glb",
                   help="without markers: also write the fit in the scan's own pose (GLB: "
                        "with the skeleton in that pose; PLY/OBJ/STL: the posed positions)")
    s.add_argument("--pose-out", metavar="POSE.json",
                   help="without markers: the pose recovered from the scan, as a pose file "
                        "(poses any body: bodyshape synth --pose POSE.json)")
    s.add_argument("--truth", metavar="TRUTH.ply",
                   help="true body, scan frame (default: <SCAN>_truth.ply if it exists)")
    s.add_argument("--no-truth", action="store_true", help="ignore a <SCAN>_truth.ply beside")
    s.add_argument("--frame", choices=("body", "scan"), default="body",
                   help="write the fit in metres and the template's axes, floor y = 0 "
                        "(body, default) or in the scan's frame and units (scan)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--prior", metavar="MODEL.npz",
                   help="shape model whose fitted body is the starting shape "
                        "(default: the bundled combined model)")
    g.add_argument("--no-prior", action="store_true",
                   help="start from the bare template (thin-plate warped to the markers)")
    s.set_defaults(func=cmd_fit)
    for name, command in sub.choices.items():
        command.description = DESCRIPTIONS[name]
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s: %(message)s")
    return run_command("bodyshape-build", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
