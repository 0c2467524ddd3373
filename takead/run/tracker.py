"""Where a run's per-round figures go: TensorBoard always (``RUN/tensorboard/rounds``), and
Weights & Biases when ``run.wandb_project`` names a project (the ``[wandb]`` extra).

Both get the same scalars, from :func:`round_scalars`, with the round as their step. The W&B run's
id is kept in ``RUN/wandb.json``, so ``takead run --resume`` goes on logging into the same W&B run.
W&B's own environment variables apply as usual (``WANDB_MODE=offline`` records locally,
``WANDB_ENTITY``, ``WANDB_DIR``).
"""

from __future__ import annotations

import json
import uuid
from pathlib import Path

from torch.utils.tensorboard import SummaryWriter

from takead.errors import InputError

WANDB_ID = "wandb.json"


def round_scalars(doc: dict) -> dict[str, float]:
    """One round's closed-loop and collection figures by tag: ``closed_loop/<split>/…`` (DS, SR, the
    Bench2Drive terms, each ability) and ``collection/…`` (takeover samples, takeovers per km and per
    trigger, env steps/s)."""
    split = doc.get("split", "test")
    out = {f"closed_loop/{split}/{k}": doc[k] for k in ("ds", "sr", "efficiency", "comfort", "rc", "is", "timeouts")}
    out.update({f"closed_loop/{split}/ability/{a}": v for a, v in doc["abilities"].items() if v is not None})
    for k, name in (("takeover_samples", "takeover_samples"), ("collection_takeovers_per_km", "takeovers_per_km"),
                    ("collection_env_steps_per_s", "env_steps_per_s"), ("expert_labels", "expert_labels")):
        if doc.get(k) is not None:
            out[f"collection/{name}"] = doc[k]
    if doc.get("expert_labels") is not None and doc.get("collection_km"):
        out["collection/expert_labels_per_km"] = doc["expert_labels"] / doc["collection_km"]
    out.update({f"collection/takeovers/{t}": n for t, n in doc.get("takeovers", {}).items()})
    out.update({f"collection/labels/{k}": n for k, n in (doc.get("labels") or {}).items() if n is not None})
    return {tag: float(v) for tag, v in out.items()}


def require_wandb(project: str) -> None:
    """Refuse ``run.wandb_project`` before a run starts when W&B is not installed."""
    if not project:
        return
    try:
        import wandb  # noqa: F401  (lazy: an optional extra, takead[wandb])
    except ImportError:
        raise InputError(f"run.wandb_project={project!r} needs Weights & Biases: pip install 'takead[wandb]'") from None


class RoundTracker:
    """Logs each round's :func:`round_scalars` to TensorBoard and, with a project, to W&B."""

    def __init__(self, out: Path, project: str = "", config: dict | None = None):
        self.out, self.project, self.config = Path(out), project, config or {}
        self._wandb = None

    def log(self, doc: dict) -> dict[str, float]:
        r, scalars = doc["round"], round_scalars(doc)
        with SummaryWriter(str(self.out / "tensorboard" / "rounds")) as w:
            for tag, v in scalars.items():
                w.add_scalar(tag, v, r)
        if self.project:
            self._wandb_run().log({"round": r, **scalars})
        return scalars

    def hparams(self, params: dict, metrics: dict[str, float]) -> None:
        """The run as one row of TensorBoard's hparams view (``RUN/tensorboard/hparams``): what it
        was run with and how its chosen round scored, so that runs side by side compare in one table
        (``tensorboard --logdir DIR_OF_RUNS``)."""
        with SummaryWriter(str(self.out / "tensorboard" / "hparams")) as w:
            w.add_hparams({k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in params.items()},
                          {f"hparams/{k}": float(v) for k, v in metrics.items()}, run_name=".")

    def _wandb_run(self):
        if self._wandb is None:
            import wandb  # lazy: an optional extra

            path = self.out / WANDB_ID
            saved = json.loads(path.read_text()) if path.is_file() else {}
            run_id = saved.get("id") or uuid.uuid4().hex[:8]
            self._wandb = wandb.init(project=self.project, id=run_id, resume="allow", name=self.out.name,
                                     dir=str(self.out), config=self.config)
            path.write_text(json.dumps({"id": run_id, "project": self.project}) + "\n")
            self._wandb.define_metric("round")
            self._wandb.define_metric("*", step_metric="round")  # rounds re-logged after a resume stay in place
        return self._wandb

    def close(self, exit_code: int = 0) -> None:
        if self._wandb is not None:
            import wandb  # lazy: an optional extra

            self._wandb.finish(exit_code=exit_code)
            self._wandb = None
            wandb.teardown()  # ends W&B's service process too: nothing of this run outlives it
