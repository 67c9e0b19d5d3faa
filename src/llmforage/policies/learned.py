"""A learned policy: a small MLP over the observation vector, run with numpy (docs/llm-foraging.md,
"Learned policy").

It decides at LLM-Foraging's three decision points (``uses_starvation``: the starvation event replaces
p_r) from the same local state a model's prompt holds, as :mod:`llmforage.decisions.features` lays it out.
A decision is the masked argmax of the network's action logits: the observation is normalised with the
running mean and variance the training kept (then clipped), passed through the hidden layers, and every
action off the whitelist's mask (:func:`~llmforage.decisions.features.action_masks`) is excluded.
FOLLOW_PHEROMONE follows the engine's roulette pick, as every other policy does.  No torch at run time: the
forward pass is a few numpy matrix products.

The weights file is one ``.npz`` archive (loaded without pickle) holding

- ``format`` (:data:`FORMAT`) and ``meta``, a JSON text: the observation ``layout_id``, the
  activation, the whitelist the network was trained with, the normalisation's ``clip`` and ``epsilon``,
  the number of hidden layers and the provenance (library versions, training configuration, seed,
  timesteps, wall time, evaluation on the training cell);
- ``obs_mean``, ``obs_var`` (one entry per feature);
- ``hidden_<i>_weight`` (out x in) and ``hidden_<i>_bias`` for each hidden layer, then ``action_weight``
  and ``action_bias`` (the action net: one logit per action code).

Weights made for another observation layout (``LAYOUT_ID``) are refused, naming both layouts.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from llmforage.config.errors import ConfigError
from llmforage.decisions.features import LAYOUT_ID, N_ACTIONS, N_FEATURES, action_masks, feature_matrix
from llmforage.decisions.observation import WHITELISTS
from llmforage.engine.requests import Actions, DecisionBatch

#: What a weights file's ``format`` entry says.
FORMAT = "llmforage-learned-policy-v1"
#: The weights shipped with the package (data/README.txt says how they were trained).
SHIPPED_WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "learned_policy.npz"
#: The hidden layers' activations a file may name (torch's module names, lower case).
ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
}


class WeightsError(ConfigError):
    """A weights file that is missing, is no weights file, or does not fit this observation layout."""


def weights_path(weights: str | Path) -> Path:
    """The file ``weights`` names: ``"shipped"`` is the packaged one."""
    return SHIPPED_WEIGHTS if str(weights) == "shipped" else Path(weights).expanduser()


class LearnedWeights:
    """A network read from a weights file: normalisation, layers, activation and metadata."""

    def __init__(
        self,
        obs_mean: np.ndarray,
        obs_var: np.ndarray,
        hidden: list[tuple[np.ndarray, np.ndarray]],
        action: tuple[np.ndarray, np.ndarray],
        meta: Mapping[str, Any],
        source: str = "<memory>",
    ) -> None:
        self.obs_mean = np.asarray(obs_mean, dtype=np.float32)
        self.obs_var = np.asarray(obs_var, dtype=np.float32)
        self.hidden = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in hidden]
        self.action = (np.asarray(action[0], np.float32), np.asarray(action[1], np.float32))
        self.meta = dict(meta)
        self.source = source
        self._check()

    @property
    def layout_id(self) -> str:
        return str(self.meta.get("layout_id"))

    @property
    def activation(self) -> str:
        return str(self.meta.get("activation"))

    @property
    def whitelist(self) -> str:
        return str(self.meta.get("whitelist", "paper"))

    @property
    def clip(self) -> float:
        return float(self.meta.get("clip", 10.0))

    @property
    def epsilon(self) -> float:
        return float(self.meta.get("epsilon", 1e-8))

    @property
    def provenance(self) -> dict[str, Any]:
        return dict(self.meta.get("provenance", {}))

    def _fail(self, why: str) -> WeightsError:
        return WeightsError(f"weights {self.source}: {why}")

    def _check(self) -> None:
        if self.layout_id != LAYOUT_ID:
            raise self._fail(
                f"made for observation layout {self.layout_id}, this llmforage's is {LAYOUT_ID}; "
                "train weights for it with: llmforage learn"
            )
        if self.activation not in ACTIVATIONS:
            raise self._fail(f"activation {self.activation!r}; allowed: {', '.join(ACTIVATIONS)}")
        if self.whitelist not in WHITELISTS:
            raise self._fail(f"whitelist {self.whitelist!r}; allowed: {', '.join(WHITELISTS)}")
        if self.obs_mean.shape != (N_FEATURES,) or self.obs_var.shape != (N_FEATURES,):
            raise self._fail(f"normalisation of shape {self.obs_mean.shape}, expected ({N_FEATURES},)")
        if not (np.all(np.isfinite(self.obs_mean)) and np.all(np.isfinite(self.obs_var))):
            raise self._fail("normalisation holds nan or inf")
        if np.any(self.obs_var < 0) or not self.clip > 0 or not self.epsilon >= 0:
            raise self._fail("negative variance, clip <= 0 or epsilon < 0 in the normalisation")
        width = N_FEATURES
        for i, (w, b) in enumerate([*self.hidden, self.action]):
            name = f"hidden_{i}" if i < len(self.hidden) else "action"
            if w.ndim != 2 or w.shape[1] != width or b.shape != (w.shape[0],):
                raise self._fail(
                    f"{name}: weight {w.shape} and bias {b.shape} do not follow a layer of {width}"
                )
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise self._fail(f"{name} holds nan or inf")
            width = w.shape[0]
        if width != N_ACTIONS:
            raise self._fail(f"the action net has {width} outputs, expected {N_ACTIONS} (one per action)")

    def normalise(self, features: np.ndarray) -> np.ndarray:
        scaled = (features - self.obs_mean) / np.sqrt(self.obs_var + np.float32(self.epsilon))
        return np.clip(scaled, -self.clip, self.clip).astype(np.float32)

    def logits(self, features: np.ndarray) -> np.ndarray:
        """(K, N_ACTIONS) action logits of raw (unnormalised) feature rows."""
        x = self.normalise(np.asarray(features, dtype=np.float32))
        act = ACTIVATIONS[self.activation]
        for w, b in self.hidden:
            x = act(x @ w.T + b)
        return x @ self.action[0].T + self.action[1]

    def arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"obs_mean": self.obs_mean, "obs_var": self.obs_var}
        for i, (w, b) in enumerate(self.hidden):
            out[f"hidden_{i}_weight"], out[f"hidden_{i}_bias"] = w, b
        out["action_weight"], out["action_bias"] = self.action
        return out

    def save(self, path: str | Path) -> Path:
        """Write the weights file (written aside, then moved: a reader never sees half a file)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {**self.meta, "hidden_layers": len(self.hidden)}
        partial = path.with_name(path.name + ".partial")
        with partial.open("wb") as handle:
            np.savez_compressed(
                handle,
                format=np.array(FORMAT),
                meta=np.array(json.dumps(meta, sort_keys=True)),
                **self.arrays(),
            )
        partial.replace(path)
        return path


def load_weights(weights: str | Path) -> LearnedWeights:
    """The network of a weights file (``"shipped"``: the packaged one); WeightsError names what is wrong."""
    path = weights_path(weights)
    shown = "shipped" if str(weights) == "shipped" else str(path)
    if not path.is_file():
        where = "" if shown == "shipped" else " (train one with: llmforage learn --out DIR)"
        raise WeightsError(f"weights {shown}: no such file{where}")
    if not zipfile.is_zipfile(path):
        raise WeightsError(f"weights {shown}: not a learned-policy weights file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            files = set(archive.files)
            if "format" not in files or str(archive["format"]) != FORMAT:
                raise WeightsError(
                    f"weights {shown}: not a learned-policy weights file (no format {FORMAT!r})"
                )
            meta = json.loads(str(archive["meta"]))
            hidden_layers = int(meta["hidden_layers"])
            hidden = [
                (archive[f"hidden_{i}_weight"], archive[f"hidden_{i}_bias"]) for i in range(hidden_layers)
            ]
            action = (archive["action_weight"], archive["action_bias"])
            mean, var = archive["obs_mean"], archive["obs_var"]
    except WeightsError:
        raise
    except (OSError, EOFError, KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
        raise WeightsError(
            f"weights {shown}: not a readable learned-policy weights file ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(meta, dict):
        raise WeightsError(f"weights {shown}: not a learned-policy weights file (its meta is no table)")
    return LearnedWeights(mean, var, hidden, action, meta, source=shown)


class LearnedPolicy:
    name = "learned"
    #: LLM-Foraging's starvation event replaces the per-check p_r give-up
    #: (docs/llm-foraging.md, "Three decision points").
    uses_starvation = True

    def __init__(
        self, weights: str | Path | LearnedWeights = "shipped", whitelist: str | None = None
    ) -> None:
        """``weights``: a weights file, ``"shipped"`` or a loaded network; ``whitelist``: the mask the
        argmax keeps to (default: the one the network was trained with)."""
        self.weights = weights if isinstance(weights, LearnedWeights) else load_weights(weights)
        self.whitelist = whitelist or self.weights.whitelist
        if self.whitelist not in WHITELISTS:
            raise ValueError(f"whitelist = {self.whitelist!r}; allowed: {', '.join(WHITELISTS)}")

    def decide(self, batch: DecisionBatch) -> Actions:
        features = feature_matrix(batch)  # checks the batch
        mask = action_masks(batch, self.whitelist).astype(bool)
        logits = np.where(mask, self.weights.logits(features), -np.inf)
        action = np.argmax(logits, axis=1).astype(np.int8)
        return Actions(action=action, pheromone=batch.pheromone_pick.copy())


def from_spec(settings: dict[str, Any], **_context: Any) -> LearnedPolicy:
    """A learned policy from a spec's settings: ``weights`` (a path or ``"shipped"``), ``whitelist``."""
    return LearnedPolicy(**settings)


__all__ = [
    "FORMAT",
    "SHIPPED_WEIGHTS",
    "LearnedPolicy",
    "LearnedWeights",
    "WeightsError",
    "from_spec",
    "load_weights",
    "weights_path",
]
