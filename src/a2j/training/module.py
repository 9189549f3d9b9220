"""The Lightning module: A2J + its loss, Adam with step decay, validation with the protocol metrics.

The A2J network is the attribute ``model`` so that checkpoint keys read ``model.*`` (what
``a2j.checkpoint.load_checkpoint`` expects). Checkpoints hold only plain values: the resolved
config as a dict (``a2j_config``) and the a2j metadata (``a2j_metadata``), never pickled
objects, so they load with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from a2j.checkpoint import metadata_for, spec_from_metadata
from a2j.codec import A2JCodec
from a2j.data.specs import DatasetSpec
from a2j.evaluation.presence import fpr_at_recall, roc_auc
from a2j.evaluation.protocol import evaluate
from a2j.losses import A2JLoss
from a2j.models.a2j import A2J
from a2j.models.config import A2JConfig
from a2j.training.config import TrainConfig
from a2j.training.schedule import lr_factor

__all__ = ["A2JModule", "NonFiniteLossError", "monitor_for", "resolve_spec", "build_model", "checkpoint_metadata"]


class NonFiniteLossError(RuntimeError):
    """The training loss became NaN or infinite; training stops, earlier checkpoints stay."""


def resolve_spec(spec: DatasetSpec, config: TrainConfig) -> DatasetSpec:
    """The dataset spec with the config's overrides: ``model.input_size`` and the ``data`` section's
    normalisation and crop cube (0/None: the dataset's own)."""
    d = config.data
    # The config's crop facts are metadata-to-be: the one metadata -> spec function applies them.
    facts = {key: getattr(d, key) for key in ("mean", "std", "cube_xy", "cube_depth")}
    facts["input_size"] = config.model.input_size or None
    return spec_from_metadata(facts, data=spec, source="training config: data")


def monitor_for(spec: DatasetSpec, monitor: str = "auto", mode: str = "auto") -> tuple[str, str]:
    """The validation metric that picks the best checkpoint, and whether lower is better.

    From the dataset's protocol: mean error (mm) for 3D data, mAP where the spec has a
    detection threshold (ITOP), the average PDJ for 2D data (K2HPD).
    """
    if monitor == "auto":
        if spec.intrinsics is None:
            monitor = "val/pdj_average"
        elif spec.map_threshold_mm is not None:
            monitor = "val/map"
        else:
            monitor = "val/mean_error_mm"
    if mode == "auto":
        mode = "max" if any(word in monitor for word in ("map", "pdj", "success")) else "min"
    return monitor, mode


def build_model(config: TrainConfig, spec: DatasetSpec) -> A2J:
    """The network of ``config.model`` (an ``A2JConfig``), its dataset fields filled from ``spec``."""
    model_config: A2JConfig = config.model.resolved(
        num_joints=spec.num_joints, depth=not spec.is_2d, input_size=spec.input_size,
    )
    if model_config.num_joints != spec.num_joints:
        raise ValueError(f"model.num_joints={model_config.num_joints}, but {spec.name} has {spec.num_joints} joints")
    return A2J(model_config)


def checkpoint_metadata(model: A2J, spec: DatasetSpec, config: TrainConfig) -> dict[str, Any]:
    """The ``a2j_metadata`` record (docs/architecture.md) for this model, spec and config."""
    return metadata_for(
        spec,
        model.architecture,
        input_size=spec.input_size,
        preprocessing=config.data.preprocessing,
        model=replace(model.config, pretrained=False).to_dict(),
        config=config.to_dict(),
    )


class A2JModule(L.LightningModule):
    """Training and validation of one A2J on one dataset.

    Batches are the dicts of ``a2j.data.dataset.A2JDataset``: ``image`` (B, 1, S, S), ``target``
    (B, K, C), ``valid`` (B, K) bool, ``crop`` (B, 6), ``joints_uvd`` (B, K, C) image labels,
    ``index`` (B,). Joints with ``valid`` False add nothing to the loss or the validation metrics.

    Exact resume: the checkpoint holds the position in the epoch (batches trained so far) and the
    Python/NumPy/torch random states; ``A2JDataModule`` continues the epoch's frame order from there.
    """

    def __init__(self, config: dict[str, Any] | TrainConfig, spec: DatasetSpec) -> None:
        super().__init__()
        self.cfg = config if isinstance(config, TrainConfig) else TrainConfig.from_dict(config)
        self.spec = spec
        self.codec = A2JCodec(spec.input_size)
        self.model = build_model(self.cfg, spec)
        # the parameters (and Adam's state, made like them) keep this layout, checkpoints too
        self._layout = torch.channels_last if self.cfg.trainer.channels_last else torch.contiguous_format
        self.model.to(memory_format=self._layout)
        lc = self.cfg.loss
        self.criterion = A2JLoss(lc.variant, surrounding=lc.surrounding, alpha=lc.alpha, lam=lc.lam,
                                 tau1=lc.tau1, tau2=lc.tau2)
        self.monitor, self.monitor_mode = monitor_for(spec, self.cfg.trainer.monitor, self.cfg.trainer.monitor_mode)
        self._val: list[tuple[torch.Tensor, ...]] = []
        self._presence: list[tuple[torch.Tensor, ...]] = []
        self.resume_position: dict[str, int] | None = None  # from a checkpoint: {"epoch", "batches"}

    # ------------------------------------------------------------------ train
    def train(self, mode: bool = True) -> A2JModule:
        super().train(mode)
        if mode:
            self._freeze_bn()
        return self

    def _freeze_bn(self) -> None:
        if self.cfg.optim.freeze_bn:
            # Running statistics instead of batch statistics; affine weights keep training.
            for m in self.model.modules():
                if isinstance(m, nn.modules.batchnorm._BatchNorm):
                    m.eval()

    def on_train_epoch_start(self) -> None:
        # Lightning does not call train() at the start of fit (it restores per-module modes
        # after validation), so the frozen BatchNorm is (re)applied here.
        self._freeze_bn()

    def forward(self, x: torch.Tensor):  # noqa: D401 - the model's output record
        return self.model(x)

    def compute_loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The loss terms of one batch (``A2JLoss`` with the batch's ``valid`` mask; with the presence
        head, ``presence``: its binary cross-entropy against the batch's ``present``, weighted into ``total``)."""
        out = self.model(batch["image"].contiguous(memory_format=self._layout))
        terms = self.criterion(out, batch["target"], self.model.anchors, mask=batch.get("valid"))
        if out.presence_logit is not None:
            present = batch["present"].to(device=out.presence_logit.device, dtype=out.presence_logit.dtype)
            terms["presence"] = F.binary_cross_entropy_with_logits(out.presence_logit, present)
            terms["total"] = terms["total"] + self.cfg.loss.presence_weight * terms["presence"]
        return terms

    def _mirror_negatives(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``loss.mirror_negatives`` of the batch's hands mirrored left to right, as no hand (config).
        Drawn from (seed, step) alone, so a resumed run draws the same."""
        share = self.cfg.loss.mirror_negatives
        if not share or not self.model.config.presence or "present" not in batch:
            return batch
        g = torch.Generator().manual_seed(int(self.cfg.trainer.seed) * 1_000_003 + int(self.global_step))
        pick = (torch.rand(len(batch["present"]), generator=g) < share).to(batch["present"].device)
        pick &= batch["present"].bool()
        if not pick.any():
            return batch
        batch = dict(batch)
        image = batch["image"].clone()
        image[pick] = torch.flip(image[pick], dims=[-1])
        batch["image"], batch["present"] = image, batch["present"] & ~pick
        batch["valid"] = batch["valid"] & ~pick[:, None]
        return batch

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        terms = self.compute_loss(self._mirror_negatives(batch))
        loss = terms["total"]
        self._check_finite(loss, terms)
        n = int(batch["image"].shape[0])
        self.log("loss", loss.detach(), prog_bar=True, logger=False, batch_size=n)
        sync = self.trainer.world_size > 1  # epoch means over all processes, not rank 0's share
        for name, value in terms.items():
            self.log(f"train/{name}", value.detach(), on_step=True, on_epoch=True, batch_size=n, sync_dist=sync)
        return loss

    def _check_finite(self, loss: torch.Tensor, terms: dict[str, torch.Tensor]) -> None:
        bad = not bool(torch.isfinite(loss.detach()).item())
        # Every rank must stop together, or the others wait forever in the next all-reduce.
        bad = bool(self.trainer.strategy.reduce_boolean_decision(bad, all=False))
        if not bad:
            return
        values = ", ".join(f"{k}={float(v.detach()):.4g}" for k, v in terms.items())
        last = next((cb.a2j_last_written for cb in self.trainer.callbacks
                     if getattr(cb, "a2j_last_written", None) is not None), None)
        kept = f"the last good checkpoint is kept: {last}" if last else "no checkpoint had been written yet"
        raise NonFiniteLossError(
            f"non-finite training loss at epoch {self.current_epoch}, step {self.global_step} ({values}); "
            f"training stopped and {kept}. Lower optim.lr, check the data (`a2j data stats`) or use "
            "trainer.precision=32-true."
        )

    def configure_optimizers(self) -> dict[str, Any]:
        """Adam (coupled L2 weight decay) and the decay of ``optim.decay_schedule`` as a LambdaLR:
        Lightning steps it once per epoch end, so the rate in epoch e is lr * ``lr_factor(e, ...)``."""
        from functools import partial

        o = self.cfg.optim
        params = list(self.model.parameters())
        # torch's fused Adam: the same update in one kernel per step; on CPU it takes a third of the
        # time of torch's default multi-tensor Adam (12 against 29-36 ms for R-18, docs/benchmarks.md)
        fused = all(p.device.type in ("cpu", "cuda") for p in params)
        opt = torch.optim.Adam(params, lr=o.lr, weight_decay=o.weight_decay, fused=fused or None)
        factor = partial(lr_factor, every=o.decay_every, factor=o.decay_factor, schedule=o.decay_schedule,
                         epochs=o.epochs)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}

    # ------------------------------------------------------------------ validation
    def on_validation_epoch_start(self) -> None:
        self._val, self._presence = [], []

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        out = self.model(batch["image"].contiguous(memory_format=self._layout))
        pred = self.codec.decode(out.joints.float(), batch["crop"].float())
        valid = batch.get("valid", torch.ones(pred.shape[:2], dtype=torch.bool, device=pred.device))
        self._val.append((batch["index"].detach(), pred.detach(), batch["joints_uvd"].detach().float(), valid))
        if out.presence_logit is not None:
            self._presence.append((batch["index"].detach(), out.presence_logit.detach().float(),
                                   batch["present"].detach()))

    def on_validation_epoch_end(self) -> None:
        if not self._val:
            return
        index = torch.cat([v[0] for v in self._val])
        pred = torch.cat([v[1] for v in self._val])
        gt = torch.cat([v[2] for v in self._val])
        valid = torch.cat([v[3] for v in self._val])
        self._val = []
        if self.trainer.world_size > 1:
            # The sampler pads with repeated frames: gather everything, keep each frame once.
            index, pred, gt, valid = (t.reshape(-1, *t.shape[2:]) for t in self.all_gather((index, pred, gt, valid)))
        order = np.unique(index.cpu().numpy(), return_index=True)[1]
        metrics = self.validation_metrics(pred.cpu().numpy()[order], gt.cpu().numpy()[order],
                                          valid.cpu().numpy()[order].astype(bool))
        metrics.update(self._presence_metrics())
        for key, value in metrics.items():
            self.log(key, value, prog_bar=key == self.monitor, sync_dist=False)

    def _presence_metrics(self) -> dict[str, float]:
        """``val/presence_auc`` and ``val/presence_fpr@99recall`` of the presence head, when the
        validation frames hold both kinds (a2j.evaluation.presence)."""
        if not self._presence:
            return {}
        index, logit, present = (torch.cat([v[k] for v in self._presence]) for k in range(3))
        self._presence = []
        if self.trainer.world_size > 1:
            index, logit, present = (t.reshape(-1) for t in self.all_gather((index, logit, present)))
        order = np.unique(index.cpu().numpy(), return_index=True)[1]
        score, label = logit.cpu().numpy()[order], present.cpu().numpy()[order].astype(bool)
        if label.all() or not label.any():
            return {}
        return {"val/presence_auc": roc_auc(score, label), "val/presence_fpr@99recall": fpr_at_recall(score, label)}

    def validation_metrics(self, pred_uvd: np.ndarray, gt_uvd: np.ndarray,
                           mask: np.ndarray | None = None) -> dict[str, float]:
        """The protocol's scalar metrics as ``val/<name>`` (N, K, C image-space arrays in; ``mask``
        (N, K) bool: False joints are left out, frames without a valid joint are skipped)."""
        try:
            # No unit checks: early in training predictions may lie off the image.
            result = evaluate(self.spec, pred_uvd.astype(np.float64), gt_uvd.astype(np.float64), check_units=False,
                              mask=mask)
        except ValueError as err:
            # E.g. shapes that do not fit the spec: record the worst value instead of stopping the run.
            self.print(f"validation metrics unavailable this epoch: {err}")
            worst = float("inf") if self.monitor_mode == "min" else float("-inf")
            return {self.monitor: worst}
        out = {f"val/{k}": float(v) for k, v in result.items()
               if isinstance(v, int | float) and not isinstance(v, bool) and k not in ("num_frames", "num_joints")}
        for key in ("pdj", "success_rate"):
            for threshold, value in (result.get(key) or {}).items():
                if key == "pdj" or threshold in ("10", "20", "40"):
                    out[f"val/{key}@{threshold}"] = float(value)
        return out

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["a2j_config"] = self.cfg.to_dict()
        checkpoint["a2j_metadata"] = checkpoint_metadata(self.model, self.spec, self.cfg)
        # Lightning's count of this epoch's batches: restored when it restarts inside an epoch (so it
        # includes the batches of every run before), reset at each epoch's start.
        done = self.trainer.fit_loop.epoch_loop.batch_progress.current.ready
        checkpoint["a2j_position"] = {"epoch": int(self.current_epoch), "batches": int(done)}
        checkpoint["a2j_random_state"] = random_states()

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        position = checkpoint.get("a2j_position")
        if position is not None:
            self.resume_position = {"epoch": int(position["epoch"]), "batches": int(position["batches"])}
        if "a2j_random_state" in checkpoint:
            restore_random_states(checkpoint["a2j_random_state"])


def random_states() -> dict[str, Any]:
    """Python, NumPy and torch (CPU) generator states as plain values (``weights_only`` loadable).

    a2j's own draws do not read them (augmentation is a function of (seed, epoch, frame)); they are
    kept so that any code that does (a user callback, dropout in a custom head) resumes exactly.
    """
    import random

    version, state, gauss = random.getstate()
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": {"version": version, "state": list(state), "gauss": gauss},
        "numpy": {"kind": kind, "keys": torch.from_numpy(np.asarray(keys, np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "torch": torch.get_rng_state(),
    }


def restore_random_states(states: dict[str, Any]) -> None:
    import random

    p = states["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))
    n = states["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    torch.set_rng_state(states["torch"])
