"""Commands: ``validate``, ``run``, ``list``, ``describe``, ``new-study``."""

from __future__ import annotations

import logging

from ..errors import BoresightError, StudyError

log = logging.getLogger("boresight.run")


def register(sub) -> None:
    p = sub.add_parser("validate", help="check a study.toml and its raw files before computing")
    p.add_argument("study", nargs="?")
    p.add_argument(
        "--all",
        action="store_true",
        help="every study under studies/ (a broken "
        "study is reported and the others are still checked)",
    )
    p.set_defaults(func=_validate)

    p = sub.add_parser(
        "run", help="run a study end to end (or --all studies), skipping what is up to date"
    )
    p.add_argument("study", nargs="?")
    p.add_argument("--all", action="store_true", help="every study under studies/")
    p.add_argument(
        "--only",
        metavar="ANALYSIS",
        help="re-run one analysis (and what it needs, if stale), then the report",
    )
    p.add_argument("--force", action="store_true", help="re-run every stage")
    p.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="ANALYSIS.NAME=VALUE",
        help="set an analysis parameter for this run (value as in TOML; the "
        "analysis may be left out with --only)",
    )
    p.add_argument(
        "--wait",
        action="store_true",
        help="wait for another run of the same study instead of refusing",
    )
    p.add_argument(
        "-j",
        "--jobs",
        type=int,
        metavar="N",
        help="run up to N stages at once, in worker processes (default: $BORESIGHT_JOBS, "
        "or the usable CPUs, at most 4; 1 runs every stage, and every part of one, in this "
        "process); the results do not depend on it",
    )
    p.set_defaults(func=_run)

    p = sub.add_parser("list", help="list studies, their analyses and what is stale")
    p.set_defaults(func=_list)

    p = sub.add_parser(
        "describe", help="an analysis's parameters and inputs (all analyses without a name)"
    )
    p.add_argument("analysis", nargs="?")
    p.add_argument("--markdown", action="store_true", help="as the README's Markdown tables")
    p.set_defaults(func=_describe)

    p = sub.add_parser("new-study", help="create studies/<name>/ from a template study")
    p.add_argument("name")
    p.add_argument(
        "--from",
        dest="template",
        default="template",
        help="a packaged template (forceplate, head-aiming, spaam, posture-hmd, "
        "template) or a study under studies/ to copy (default: template)",
    )
    p.set_defaults(func=_new_study)


def _validate(args) -> int:
    from ..study import all_studies
    from ..validate import check_study

    if not args.all and not args.study:
        raise StudyError("name a study or pass --all", key="study")
    names = all_studies() if args.all else [args.study]
    bad = []
    for name in names:
        st, problems, notes = check_study(name)
        for n in notes:
            log.info(f"{name}: {n}")
        for p in problems:
            log.error(p)
        if problems:
            bad.append((name, len(problems)))
        else:
            log.info(f"{st.name}: study.toml valid")
    if bad and not args.all:
        raise StudyError(f"{bad[0][1]} problem(s) found (listed above)", key=args.study)
    if bad:
        raise StudyError(
            f"problems found (listed above) in {', '.join(f'{n} ({k})' for n, k in bad)}",
            key="validate --all",
        )
    return 0


def parse_overrides(items: list[str], only: str | None = None) -> dict:
    """``["sway_conditions.n_boot=500"]`` -> ``{"sway_conditions": {"n_boot": 500}}``; with
    ``--only A`` a bare ``n_boot=500`` is a parameter of A."""
    from ..options import parse_option

    out: dict = {}
    for item in items:
        k, v = parse_option(item)
        if "." in k:
            an, k = k.split(".", 1)
        elif only:
            an = only
        else:
            raise StudyError(f"--param {item!r}: expected ANALYSIS.NAME=VALUE", key="--param")
        out.setdefault(an, {})[k] = v
    return out


def _run(args) -> int:
    from ..study import all_studies
    from .executor import run_all

    if not args.all and not args.study:
        raise StudyError("name a study or pass --all", key="study")
    names = None if args.all else [args.study]
    if args.all and not all_studies():
        log.info("no studies under studies/")
    from .parallel import default_jobs

    if args.jobs is not None and args.jobs < 1:
        raise StudyError(f"--jobs {args.jobs}: expected 1 or more", key="--jobs")
    run_all(
        names,
        only=args.only,
        force=args.force,
        overrides=parse_overrides(args.param, args.only),
        wait=args.wait,
        jobs=args.jobs if args.jobs is not None else default_jobs(),
    )
    return 0


def _list(args) -> int:
    from analyses import REGISTRY

    from ..study import all_studies, load_study
    from .executor import study_status
    from .hashing import HashCache

    cache = HashCache()
    names = all_studies()
    if not names:
        print("no studies under studies/ (boresight new-study <name> creates one)")
    for n in names:
        try:
            st = load_study(n)
            rows = study_status(n, cache)
        except BoresightError as e:
            print(f"{n}: invalid: {e}")
            continue
        title = st.config["study"].get("title", "")
        kind = " (simulated)" if st.simulated else ""
        print(f"{n}{kind}: {title}")
        w = max(len(s) for s, _ in rows)
        for s, why in rows:
            mark = " " if why == "up to date" else "*"
            print(f"  {mark} {s.replace('analysis:', ''):<{w}}  {why}")
    cache.save()
    print(f"analyses available: {', '.join(sorted(REGISTRY)) or 'none'}")
    print("(* = will run on the next `boresight run`)")
    return 0


def _describe(args) -> int:
    import analyses

    names = [args.analysis] if args.analysis else sorted(analyses.REGISTRY)
    print("\n\n".join(analyses.describe(n, markdown=args.markdown) for n in names))
    return 0


def _new_study(args) -> int:
    from ..study import new_study
    from .manifest import rel

    dst = new_study(args.name, args.template)
    log.info(
        f"created {rel(dst)}: edit {rel(dst / 'study.toml')}, put raw logs under "
        f"{rel(dst / 'raw')}, then `boresight validate {args.name}` and "
        f"`boresight run {args.name}`"
    )
    return 0
