"""`ard studio export STUDY`: a study's answers as a tidy table, one row per answer.

    ard studio export STUDY [--home DIR] [--service HOST:PORT] [--service-token T] [--out DIR]
                            [--num-deploy-tasks N]

Columns: participant, position, acquisition (unblinded here), block, block_label, round, step,
design_id, version, environment_id, environment (the task vector as JSON), one ``w_FEATURE`` per
proxy weight, one ``rating_I`` per statement (empty at round 0: nothing was proposed yet),
design_seconds and rating_seconds (the steps' start to their submission), one ``violations_NAME``
per violation of the world and ``violations_total`` (the proxy's plans on the world's deploy sample,
the service's Evaluate, mean count per trajectory) and regret (Evaluate's mean relative regret,
where the world has a true reward). Proxies are read from the service's session (the truth for
them); evaluations are cached in the studio's store per (design, version, deploy size).

Writes OUT/STUDY.csv and OUT/STUDY.json (``{"study": ..., "columns": [...], "rows": [...]}``).
Without --service it starts an `ard serve` of its own over HOME/ard.sqlite with the studio's kept
token: run it after the studio stopped, or point --service at the service the studio uses.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import grpc

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_studio.storage import StepRow, StudioStore, StudyRow
from ard_pp_studio.studies import StudyConfig, block_label

logger = logging.getLogger(__name__)

DEFAULT_HOME = "~/.local/share/ard-pp/studio"
STORE_NAME = "studio.sqlite"
DEFAULT_DEPLOY_TASKS = 20


class ExportService(Protocol):
    """The blocking service calls the export needs (ard_pp_service.client.ArdClient has them)."""

    def get_session(self, session_id: str, timeout: float | None = None) -> pb.Session: ...

    def evaluate(
        self,
        session_id: str,
        weights: Mapping[str, Mapping[str, float]] | None = None,
        num_posterior_samples: int = 0,
        num_deploy_tasks: int = 0,
        timeout: float | None = None,
    ) -> pb.EvaluateResponse: ...


@dataclass(frozen=True)
class Export:
    """A study's export: its settings, the table's columns in order and its rows."""

    study: dict[str, Any]
    columns: list[str]
    rows: list[dict[str, Any]]


def find_study(store: StudioStore, study: str) -> StudyRow:
    """A study by id, else by name (the newest of that name); ValueError naming both when neither."""
    row = store.study(study) or store.study_by_name(study)
    if row is None:
        raise ValueError(f"no study with id or name {study!r} in {store.path}")
    return row


def evaluation(
    store: StudioStore, service: ExportService, design_id: str, version: int, proxy: Mapping[str, float], num: int
) -> dict[str, Any]:
    """``{"violations": {name: mean count}, "regret": float}`` of a proxy on the deploy sample (cached)."""
    cached = store.cached_evaluation(design_id, version, num)
    if cached is not None:
        return cached
    reply = service.evaluate(design_id, {"proxy": proxy}, num_deploy_tasks=num)
    first = reply.evaluations[0]
    result = {"violations": dict(first.violations), "regret": float(first.mean_regret), "num_tasks": reply.num_tasks}
    store.cache_evaluation(design_id, version, num, result)
    return result


def seconds(step: StepRow | None) -> float:
    """A step's duration (start to submission), NaN when there is none or it has not ended."""
    if step is None or step.ended_at is None:
        return math.nan
    return step.ended_at - step.started_at


def collect(store: StudioStore, service: ExportService, study: StudyRow, num_deploy_tasks: int) -> Export:
    """Every answer of a study's participants as one row each (participants, then steps, in order)."""
    config = StudyConfig.from_json(study.config)
    statements = [f"rating_{i + 1}" for i in range(len(config.statements))]
    features: list[str] = []
    violation_names: list[str] = []
    rows: list[dict[str, Any]] = []
    sessions: dict[str, pb.Session] = {}
    for participant in store.participants(study.study_id):
        steps = {s.step_index: s for s in store.steps(participant.participant_id)}
        ratings = {r.step_index: r for r in store.ratings(participant.participant_id)}
        for answer in store.answers(participant.participant_id):
            step = steps[answer.step_index]
            session = sessions.get(answer.design_id)
            if session is None:
                session = sessions[answer.design_id] = service.get_session(answer.design_id)
            update = next((u for u in session.updates if u.version == answer.version), None)
            proxy = dict(update.proxy) if update is not None else dict(answer.proxy)
            if update is None:
                logger.warning(
                    "design %s has no version %d: the store's proxy is used", answer.design_id, answer.version
                )
            elif proxy != answer.proxy:
                logger.warning(
                    "design %s version %d: the service's proxy differs from the store's; the service's is exported",
                    answer.design_id,
                    answer.version,
                )
            environments = {e.environment_id: list(e.environment.task) for e in session.environments}
            # The rate step before a design step of round >= 1 is the same block's rating of that round.
            before = steps.get(answer.step_index - 1)
            rated = before if before is not None and before.kind == "rate" and before.round == step.round else None
            rating = ratings.get(rated.step_index) if rated is not None else None
            evaluated = evaluation(store, service, answer.design_id, answer.version, proxy, num_deploy_tasks)
            row: dict[str, Any] = {
                "participant": participant.participant_id,
                "position": participant.position,
                "acquisition": participant.acquisitions[step.block - 1],
                "block": step.block,
                "block_label": block_label(step.block),
                "round": step.round,
                "step": step.step_index,
                "design_id": answer.design_id,
                "version": answer.version,
                "environment_id": answer.environment_id,
                "environment": json.dumps(environments.get(answer.environment_id)),
            }
            # The session's feature order (the service's map has none).
            for feature in [*session.features, *sorted(set(proxy) - set(session.features))]:
                if feature in proxy:
                    row[f"w_{feature}"] = proxy[feature]
                    if feature not in features:
                        features.append(feature)
            for i, name in enumerate(statements):
                row[name] = rating.ratings[i] if rating is not None else math.nan
            row["design_seconds"] = seconds(step)
            row["rating_seconds"] = seconds(rated)
            for name, count in evaluated["violations"].items():
                row[f"violations_{name}"] = count
                if name not in violation_names:
                    violation_names.append(name)
            row["violations_total"] = float(sum(evaluated["violations"].values()))
            row["regret"] = evaluated["regret"]
            rows.append(row)
    head = [
        "participant",
        "position",
        "acquisition",
        "block",
        "block_label",
        "round",
        "step",
        "design_id",
        "version",
        "environment_id",
        "environment",
    ]
    columns = [
        *head,
        *(f"w_{f}" for f in features),
        *statements,
        "design_seconds",
        "rating_seconds",
        *(f"violations_{v}" for v in violation_names),
        "violations_total",
        "regret",
    ]
    return Export({"id": study.study_id, **config.to_json()}, columns, rows)


def _json_value(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def write(export: Export, out: Path, name: str) -> tuple[Path, Path]:
    """OUT/NAME.csv and OUT/NAME.json; returns their paths."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / f"{name}.csv", out / f"{name}.json"
    frame = pd.DataFrame(export.rows, columns=export.columns)
    for column in export.columns:
        if column.startswith("rating_") and column != "rating_seconds":
            frame[column] = frame[column].astype("Int64")  # whole numbers, empty at round 0
    frame.to_csv(csv_path, index=False)
    rows = [{c: _json_value(row.get(c, math.nan)) for c in export.columns} for row in export.rows]
    document = {"study": export.study, "columns": export.columns, "rows": rows}
    json_path.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n")
    return csv_path, json_path


def file_name(study: StudyRow) -> str:
    """The export's file stem: the study's name made safe for a file name."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in study.name).strip("._") or study.study_id
    return safe[:100]


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The options export and report share."""
    env = os.environ
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("study", help="the study's id or name")
    p.add_argument("--home", default=env.get("ARD_STUDIO_HOME", DEFAULT_HOME), help="the studio's folder")
    p.add_argument(
        "--service",
        default=env.get("ARD_STUDIO_SERVICE"),
        metavar="HOST:PORT",
        help="a running `ard serve` with the study's sessions; default: start one over HOME/ard.sqlite",
    )
    p.add_argument("--service-token", default=env.get("ARD_STUDIO_SERVICE_TOKEN"), help="bearer token for --service")
    p.add_argument("--out", default=".", help="the folder to write to (default: the current one)")
    p.add_argument(
        "--num-deploy-tasks",
        type=int,
        default=DEFAULT_DEPLOY_TASKS,
        help=f"deploy environments per evaluation (default {DEFAULT_DEPLOY_TASKS}, at most 500)",
    )
    return p


def with_service[T](args: argparse.Namespace, work: Callable[[ExportService], T]) -> T:
    """Run ``work`` with a client of --service, or of an `ard serve` started over HOME/ard.sqlite."""
    from ard_pp_service.client import ArdClient

    if args.service:
        with ArdClient(args.service, args.service_token) as client:
            return work(client)
    from ard_pp_studio.launcher import OwnService, wait_for_service

    own = OwnService(Path(args.home).expanduser(), ())
    try:
        wait_for_service(own.address, own.token)
        with ArdClient(own.address, own.token) as client:
            return work(client)
    finally:
        own.stop()


def export_study(args: argparse.Namespace) -> tuple[Export, str]:
    """The study's export (from the parsed options) and its file stem."""
    home = Path(args.home).expanduser()
    if not 1 <= args.num_deploy_tasks <= 500:
        raise ValueError(f"--num-deploy-tasks must be 1 to 500, got {args.num_deploy_tasks}")
    if not (home / STORE_NAME).exists():
        raise ValueError(f"no studio store at {home / STORE_NAME}")
    store = StudioStore(home / STORE_NAME)
    try:
        study = find_study(store, args.study)
        return with_service(args, lambda client: collect(store, client, study, args.num_deploy_tasks)), file_name(study)
    finally:
        store.close()


def main(argv: list[str] | None = None) -> int:
    """`ard studio export`; the exit status."""
    args = parser("ard studio export", "A study's answers as CSV and JSON, one row per answer.").parse_args(
        sys.argv[1:] if argv is None else argv
    )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        export, name = export_study(args)
    except (ValueError, RuntimeError) as error:  # RuntimeError: the own service did not start
        logger.error("%s", error)
        return 1
    except grpc.RpcError as error:
        logger.error("the service refused or failed: %s %s", error.code().name, error.details())
        return 1
    csv_path, json_path = write(export, Path(args.out), name)
    sys.stdout.write(f"{len(export.rows)} answers: {csv_path} {json_path}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
