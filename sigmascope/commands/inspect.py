"""``sigmascope inspect RECORD``: what one run record holds, for people or as JSON."""

from __future__ import annotations

import json
from pathlib import Path

from sigmascope.commands.common import UsageError, point

NAME = "inspect"
HELP = "summarize a run record"


def add_arguments(parser) -> None:
    parser.add_argument("record", type=Path)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def extras(args) -> list[str]:
    return []


def run(args) -> int:
    from sigmascope.optimizers import RunRecord

    if args.record.is_dir():
        raise UsageError(f"{args.record} is a folder; inspect takes one run record (*.run.npz)")
    record = RunRecord.load(args.record)
    summary = record.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    config = {k: v for k, v in summary["config"].items() if k != "name"}
    print(f"run record  {args.record}")
    print(f"landscape   {summary['landscape']}")
    print(f"optimizer   {summary['optimizer']}  " + " ".join(f"{k}={v}" for k, v in config.items()))
    print(f"seed        {summary['seed']}")
    print(f"iterations  {summary['iterations']}   evaluations {summary['evaluations']}"
          f"   non-finite fitness {summary['nonfinite']}")
    print(f"start       {point(record.mean_trajectory[0])}")
    print(f"final mean  {point(record.final_mean)}")
    print(f"final fitness at the mean {summary['final_fitness']}")
    print(f"final expected fitness    {summary['final_expected_fitness']}")
    print(f"runner      {record.run.get('runner')}  ({record.run.get('wall_time')})")
    return 0
