"""``iwip-fmu sweep CAMPAIGN``: a robustness campaign on Dask (``run_campaign``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from iwip_fmu.fileio import jsonable

from ..ensure import ensure_fmus
from ..ssp import read_ssd
from ..studies.sweep import CampaignError, list_campaigns, load_campaign, read_journal, run_campaign


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``iwip-fmu sweep``."""
    p.add_argument(
        "campaign",
        help=f"campaign TOML file or shipped campaign name ({', '.join(list_campaigns())})",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: out/sweeps/<campaign name>/); "
        "rerun with the same folder to resume",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local Dask worker processes (default: the CPU count); 0 = serial, in this process",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of an existing Dask scheduler (e.g. tcp://host:8786)",
    )
    p.add_argument(
        "--fmu-dir",
        type=Path,
        default=None,
        help="folder of the FMUs (default: fmus/build/; built if missing)",
    )
    p.add_argument(
        "--ssd",
        type=Path,
        default=None,
        help="system structure (default: the base scenario's or the shipped one)",
    )
    p.add_argument("--limit", type=int, default=None, help="run at most N missing cases, then stop")
    p.add_argument(
        "--retry-failed", action="store_true", help="rerun the cases journaled as failed"
    )
    p.add_argument(
        "--list", action="store_true", help="print the cases (id, variant, inputs) and exit"
    )
    p.add_argument("--no-figures", action="store_true", help="do not write the summary figures")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")


def run(args: argparse.Namespace) -> int:
    """Run the campaign; 0 when every case has a result, 2 when some are missing."""
    if args.workers is not None and args.workers < 0:
        raise CampaignError("--workers: expected an integer >= 0")
    # parse -> system (read once, by the campaign when --ssd is not given) -> build -> master
    camp = load_campaign(args.campaign, system=read_ssd(args.ssd) if args.ssd else None)
    if args.list:
        for c in camp.cases():
            print(c.case, c.variant, json.dumps(jsonable({**c.inputs, **c.derived})))
        return 0
    ensure_fmus(camp.structure, args.fmu_dir, command="sweep")
    out = args.out if args.out is not None else Path("out") / "sweeps" / camp.name
    try:
        res = run_campaign(
            camp,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            ssd=camp.structure,
            fmu_dir=args.fmu_dir,
            limit=args.limit,
            figures=not args.no_figures,
            retry_failed=args.retry_failed,
        )
    except KeyboardInterrupt:
        print(
            f"iwip-fmu sweep: interrupted; {len(read_journal(out))} of {camp.n_cases} cases journaled in "
            f"{out}/journal; rerun with --out {out} to resume",
            file=sys.stderr,
        )
        raise
    if not args.quiet:
        _report(camp, res, out)
    if res.missing:
        print(
            f"iwip-fmu sweep: {len(res.missing)} cases missing; rerun with --out {out} to resume",
            file=sys.stderr,
        )
        return 2
    return 0


def _report(camp, res, out: Path) -> None:
    df = res.table
    print(
        f"{camp.name}: {camp.n_cases} cases; ran {len(res.ran)}, skipped {len(res.skipped)} (journaled), "
        f"missing {len(res.missing)}; {res.wall_time:.1f} s"
    )
    if len(df):
        for name in [v.name for v in camp.variants]:
            g = df[df["scheme"] == name]
            if len(g):
                print(
                    f"  {name}: success {g['success'].mean():.1%} of {len(g)}, failed runs {(g['status'] != 'ok').sum()}"
                )
    print(
        f"results: {out}/results.parquet, results.csv, summary.json"
        + "".join(f", {p.name}" for p in res.figures)
    )
