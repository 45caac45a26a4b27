"""The reward card: what a design session hands to a robot stack (docs/reward-card.md).

A small JSON document (`RewardCard`, pydantic; its JSON Schema is docs/reward-card.schema.json)
with the features, the recommended weights (the posterior mean of w and the MAP draw's w, each
feature with its 90 % equal-tailed interval), a summary of the posterior, the evidence it was
designed on (environments and proxies), the proposals made, the session's settings and the
package versions. The posterior's draws themselves are an ArviZ netCDF file beside it, named in
the card with its sha256 (`PosteriorSamples`), so the JSON stays small.

    card = RewardCard.load("out/card/reward_card.json")     # validated
    weights = card.weights_by_name("mean")                   # feature -> w
    tree = card.load_samples()                               # ArviZ DataTree, checksum checked
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import platform
import re
import sys
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, JsonValue, PrivateAttr

from ard_pp.errors import InvalidInputError

if TYPE_CHECKING:
    from xarray import DataTree

    from ard_pp.infer import Posterior
    from ard_pp.model import ModelConfig, ObservationData

log = logging.getLogger(__name__)

SCHEMA_VERSION: Literal[1] = 1
CARD_FILE_NAME = "reward_card.json"
SAMPLES_FILE_NAME = "posterior.nc"
INTERVAL_PROBABILITY = 0.9
# The packages whose versions a card records (those that decide the numbers in it).
VERSIONED_PACKAGES = ("ard-pp", "jax", "jaxlib", "blackjax", "numpyro", "arviz", "numpy", "pydantic")
# Draws whose log posterior is evaluated at once when the MAP draw is looked for: bounds the
# (draws, observations, normalisers) intermediate of the model (1024 x 20,000 normalisers: 80 MB).
MAP_CHUNK = 1024

Weighting = Literal["mean", "map"]
# A JSON list of numbers (or nulls) spread over lines by indentation.
NUMBER_LIST = re.compile(r"\[\s*((?:(?:-?[0-9][0-9.eE+-]*|null),?\s*)+)\]")


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class WorldRecord(_Model):
    """The world the card's weights are for."""

    name: str = Field(description="The world's name, as a session's config.world takes it.")
    version: str | None = Field(
        description="The distribution and version that installs the world ('ard-pp 0.1.0'); null for a remote world."
    )
    horizon: int = Field(description="Time steps H of a trajectory.")
    violation_names: list[str] = Field(description="The violations the world counts per trajectory.")


class FeatureWeight(_Model):
    """One feature's recommended weight w (linear scale; a return is sum_f w_f * feature_f)."""

    feature: str
    mean: float = Field(description="Posterior mean of w.")
    map: float = Field(description="w of the posterior draw with the largest unnormalised log posterior.")
    interval_low: float = Field(description="Lower end of the equal-tailed interval of w (exp of that of log w).")
    interval_high: float = Field(description="Upper end of the interval.")
    log_mean: float = Field(description="Posterior mean of log w.")
    log_sd: float = Field(description="Posterior standard deviation of log w.")
    ess: float = Field(description="Effective sample size: particle ESS (SIR, SMC) or bulk ESS (MCMC).")
    rhat: float | None = Field(description="R-hat across chains; null where it does not apply (one chain, particles).")


class Interval(_Model):
    """The kind and probability of the intervals."""

    kind: Literal["equal_tailed"] = "equal_tailed"
    probability: float = Field(default=INTERVAL_PROBABILITY, gt=0, lt=1)


class PosteriorSamples(_Model):
    """The netCDF file of the posterior's draws, beside the card."""

    file: str = Field(description="File name, relative to the card's folder.")
    sha256: str = Field(pattern="^[0-9a-f]{64}$", description="SHA-256 of the file's bytes, hex.")
    num_bytes: int = Field(ge=0)
    format: Literal["arviz-netcdf"] = Field(
        default="arviz-netcdf",
        description="An ArviZ DataTree: group posterior, variables log_reward_weight and reward_weight "
        "(chain, draw, feature), equally weighted draws.",
    )


class PosteriorRecord(_Model):
    """How the weights were inferred."""

    backend: str = Field(description="sir, smc, mcmc or rwm.")
    num_chains: int
    num_draws: int = Field(description="Draws (particles) of the posterior, all chains.")
    num_observations: int = Field(description="Proxies the posterior conditions on.")
    map_log_posterior: float = Field(description="The MAP draw's unnormalised log posterior.")
    warnings: list[str] = Field(description="Plain-language diagnostics (degenerate weights, R-hat, ...).")
    samples: PosteriorSamples


class EnvironmentRecord(_Model):
    """An environment of the evidence, by its id in the session."""

    environment_id: str
    task: list[float] = Field(description="The world's task vector.")


class ProxyRecord(_Model):
    """One proxy the designer gave: an observation of the model."""

    version: int = Field(description="The session version this update made (1 for the first).")
    proxy: dict[str, float] = Field(description="Feature -> weight, as the designer tuned it.")
    environment_ids: list[str] = Field(description="The environments it counted for.")
    add_feature: str = Field(default="", description="The feature added with it, or empty.")


class EvidenceRecord(_Model):
    """What the design was done on."""

    environments: list[EnvironmentRecord] = Field(description="Every environment a proxy counted for.")
    proxies: list[ProxyRecord] = Field(description="Oldest first.")


class AcquisitionRecord(_Model):
    """One proposal the service made (ProposeEnvironment)."""

    version: int = Field(description="The session version it was computed on.")
    acquisition: str = Field(description="max_info, random, difficult or violations.")
    environment_ids: list[str] = Field(description="The proposed environments, best first.")
    scores: list[float | None] = Field(description="Their acquisition scores (null where not finite).")


class RewardCard(_Model):
    """A session's reward card: see docs/reward-card.md for every field."""

    schema_version: Literal[1] = SCHEMA_VERSION
    created_time: datetime = Field(description="When the card was written (UTC).")
    session_id: str
    session_version: int = Field(description="The number of updates the posterior includes.")
    world: WorldRecord
    features: list[str] = Field(description="The active features, in the order of every vector here.")
    weights: list[FeatureWeight] = Field(description="One per feature, in `features` order.")
    interval: Interval
    posterior: PosteriorRecord
    evidence: EvidenceRecord
    acquisitions: list[AcquisitionRecord] = Field(description="Proposals made in the session, oldest first.")
    settings: dict[str, JsonValue] = Field(description="The session's configuration, defaults filled in.")
    versions: dict[str, str] = Field(description="Python's and the packages' versions that computed the card.")

    _directory: Path | None = PrivateAttr(default=None)

    def weights_by_name(self, which: Weighting = "mean") -> dict[str, float]:
        """feature -> recommended w: the posterior mean (`mean`, risk-neutral) or the MAP draw's."""
        if which not in ("mean", "map"):
            raise InvalidInputError(f"which must be 'mean' or 'map', got {str(which)[:64]!r}", "which")
        return {row.feature: row.mean if which == "mean" else row.map for row in self.weights}

    def weight_vector(self, which: Weighting = "mean") -> NDArray[np.float64]:
        """The recommended weights (F,) in `features` order."""
        values = self.weights_by_name(which)
        return np.array([values[f] for f in self.features], dtype=np.float64)

    def to_json(self) -> str:
        """The card as JSON text: indented, for a person reads it too, with lists of numbers (task
        vectors) on one line each."""
        return NUMBER_LIST.sub(_one_line, self.model_dump_json(indent=2)) + "\n"

    @classmethod
    def load(cls, path: str | Path) -> RewardCard:
        """Read and validate a card (pydantic.ValidationError where it is not one); `load_samples`
        then finds its netCDF file beside it."""
        card_path = Path(path)
        card = cls.model_validate_json(card_path.read_bytes())
        card._directory = card_path.parent
        return card

    def samples_path(self, directory: str | Path | None = None) -> Path:
        """Where the netCDF file is: in `directory`, else beside the card it was loaded from."""
        folder = Path(directory) if directory is not None else self._directory
        if folder is None:
            raise InvalidInputError("the card was not loaded from a file: pass the folder of its samples", "directory")
        return folder / self.posterior.samples.file

    def load_samples(self, directory: str | Path | None = None) -> DataTree:
        """The posterior's draws as an ArviZ DataTree, after checking the file's sha256.

        Raises:
          InvalidInputError: the file's bytes are not those the card names (field `posterior.samples.sha256`).
        """
        import arviz as az

        path = self.samples_path(directory)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest != self.posterior.samples.sha256:
            raise InvalidInputError(
                f"{path.name} has sha256 {digest}, the card names {self.posterior.samples.sha256}: not its samples",
                "posterior.samples.sha256",
            )
        tree: DataTree = az.from_netcdf(str(path))
        return tree

    def write(self, directory: str | Path, netcdf: bytes) -> Path:
        """Write the card (`CARD_FILE_NAME`) and its netCDF bytes into `directory`; returns the card's path.

        Raises:
          InvalidInputError: `netcdf` is not the file the card names (field `netcdf`).
        """
        if hashlib.sha256(netcdf).hexdigest() != self.posterior.samples.sha256:
            raise InvalidInputError("the netCDF bytes are not those the card names (sha256)", "netcdf")
        folder = Path(directory)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / self.posterior.samples.file).write_bytes(netcdf)
        card_path = folder / CARD_FILE_NAME
        card_path.write_text(self.to_json(), encoding="utf-8")
        return card_path


def _one_line(match: re.Match[str]) -> str:
    """A matched list of numbers (`NUMBER_LIST`) on one line."""
    return "[" + " ".join(match.group(1).split()) + "]"  # "0.0,", "3.0" -> "0.0, 3.0"


def load_reward_card(path: str | Path) -> RewardCard:
    """A validated reward card from its JSON file (`RewardCard.load`)."""
    return RewardCard.load(path)


def json_schema() -> dict[str, Any]:
    """The card's JSON Schema (committed as docs/reward-card.schema.json)."""
    schema: dict[str, Any] = RewardCard.model_json_schema(mode="serialization")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def schema_text() -> str:
    """`json_schema()` as the committed file's text."""
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"


def package_versions() -> dict[str, str]:
    """Python's version and those of `VERSIONED_PACKAGES` that are installed."""
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def installed_world_version(name: str) -> str | None:
    """'DIST VERSION' of the distribution installing world `name`; None where none does (a remote world)."""
    from ard_pp.env import installed_worlds

    point = installed_worlds().get(name)
    dist = point.dist if point is not None else None
    return f"{dist.name} {dist.version}" if dist is not None else None


def map_draw(posterior: Posterior, data: ObservationData, config: ModelConfig) -> tuple[int, float]:
    """The draw of `posterior` (flat index into `Posterior.flat()`) with the largest unnormalised
    log posterior, and that value; the first among equals.

    Evaluated on the distinct draws only (resampled particle sets repeat many), `MAP_CHUNK` at a
    time, the last chunk padded, so every call evaluates the same shapes.
    """
    from ard_pp.deploy import log_posterior_of

    draws, _ = posterior.flat()
    distinct, first = np.unique(np.asarray(draws, np.float32), axis=0, return_index=True)
    order = np.argsort(first)  # in order of first appearance: ties go to the earliest draw
    distinct, first = distinct[order], first[order]
    values = np.empty(len(distinct))
    chunk = min(MAP_CHUNK, len(distinct))
    for start in range(0, len(distinct), chunk):
        rows = distinct[start : start + chunk]
        padded = np.concatenate([rows, np.repeat(rows[-1:], chunk - len(rows), axis=0)])
        values[start : start + len(rows)] = log_posterior_of(np.exp(padded), data, config)[: len(rows)]
    finite = np.where(np.isnan(values), -np.inf, values)
    best = int(np.argmax(finite))
    return int(first[best]), float(values[best])


def build_reward_card(
    *,
    posterior: Posterior,
    map_index: int,
    map_log_posterior: float,
    session_id: str,
    session_version: int,
    world: WorldRecord,
    evidence: EvidenceRecord,
    acquisitions: Sequence[AcquisitionRecord],
    settings: Mapping[str, JsonValue],
    netcdf: bytes,
    created_time: datetime | None = None,
) -> RewardCard:
    """The card of a session's posterior.

    Args:
      posterior: the session's posterior over θ = log w.
      map_index: the MAP draw's flat index (`map_draw`).
      netcdf: the bytes of the samples' file (`ard_pp.diagnostics.to_netcdf_bytes`), checksummed here.
    """
    from ard_pp import diagnostics

    table = diagnostics.summary(posterior, ci_prob=INTERVAL_PROBABILITY)
    # In float64 (the draws are float32): E[w] of a wide posterior spans orders of magnitude.
    draws = np.asarray(posterior.flat()[0], np.float64)
    log_p = np.asarray(posterior.log_importance_weights, np.float64).reshape(-1)
    probabilities = np.exp(log_p - np.logaddexp.reduce(log_p))
    weight_means = probabilities @ np.exp(draws)
    map_weights = np.exp(draws[map_index])
    percent = round(INTERVAL_PROBABILITY * 100)
    rows = []
    for i, feature in enumerate(posterior.features):
        row = table.loc[feature]
        ess = row["particle_ess"] if "particle_ess" in table.columns else row["ess_bulk"]
        rhat = float(row["r_hat"]) if "r_hat" in table.columns else math.nan
        rows.append(
            FeatureWeight(
                feature=feature,
                mean=float(weight_means[i]),
                map=float(map_weights[i]),
                interval_low=float(np.exp(row[f"eti{percent}_lb"])),
                interval_high=float(np.exp(row[f"eti{percent}_ub"])),
                log_mean=float(row["mean"]),
                log_sd=float(row["sd"]),
                ess=float(ess),
                rhat=rhat if math.isfinite(rhat) else None,
            )
        )
    record = PosteriorRecord(
        backend=posterior.backend,
        num_chains=posterior.num_chains,
        num_draws=posterior.num_draws,
        num_observations=posterior.num_observations,
        map_log_posterior=map_log_posterior,
        warnings=diagnostics.warnings(posterior),
        samples=PosteriorSamples(
            file=SAMPLES_FILE_NAME, sha256=hashlib.sha256(netcdf).hexdigest(), num_bytes=len(netcdf)
        ),
    )
    return RewardCard(
        created_time=created_time or datetime.now(UTC).replace(microsecond=0),
        session_id=session_id,
        session_version=session_version,
        world=world,
        features=list(posterior.features),
        weights=rows,
        interval=Interval(),
        posterior=record,
        evidence=evidence,
        acquisitions=list(acquisitions),
        settings=dict(settings),
        versions=package_versions(),
    )


def main() -> None:
    """`python -m ard_pp_service.reward_card > docs/reward-card.schema.json`: print the card's JSON Schema."""
    sys.stdout.write(schema_text())


if __name__ == "__main__":
    main()
