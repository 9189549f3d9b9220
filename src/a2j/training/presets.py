"""Training presets, each value with where it comes from (its provenance), as data.

A preset is a list of ``Setting(key, value, source, note)``: ``key`` a dotted config key, ``source``
one of ``SOURCES`` — the authors' released training code (spec §4.1 NYU, §4.2 ITOP), the paper's
text (spec §2-§4), or a2j's own choice (the note says why). ``preset_dict`` gives the nested dict
``TrainConfig.from_dict`` reads; ``provenance`` gives the settings for ``a2j train --list-presets``
and docs/training.md. Keys a preset does not set keep ``TrainConfig``'s defaults (infrastructure:
devices, logging, checkpoint cadence).

* ``nyu``, ``itop-side``, ``itop-top``: the authors' released training code, value by value.
* ``icvl``, ``hands2017``, ``msra``: the NYU code's recipe (the nearest released one) with the
  paper's epochs and decay period for that dataset; ``k2hpd``: the ITOP code's recipe without the
  depth branch, with the paper's epochs.
* ``<name>-paper``: the paper's text (spec §3/§4) for the same dataset.
* ``synth-hand``, ``synth-body``: small CPU recipes for the synthetic datasets of ``a2j synth``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = [
    "PRESETS", "SOURCES", "DOC_GROUPS", "Setting", "preset_dict", "preset_names", "provenance", "provenance_markdown",
]

SOURCES = {
    "§4.1": "the authors' released NYU training code (spec §4.1)",
    "§4.2": "the authors' released ITOP training code (spec §4.2)",
    "§4.2 log": "the authors' ITOP training log, where it and the released script differ (spec §4.2)",
    "paper": "the paper's text (spec §2-§4)",
    "spec": "the dataset's facts (a2j.data.specs, spec §5)",
    "a2j": "a2j's own choice (see the note)",
}


@dataclass(frozen=True)
class Setting:
    key: str          # dotted config key, e.g. "optim.lr"
    value: Any
    source: str       # a key of SOURCES
    note: str = ""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"preset setting {self.key}: unknown source {self.source!r}")


S = Setting
_VAL = "model selection on a held-out 5 % of the training split, never on the test set"
_ALL = ("the authors trained on every frame of the training split (NYU: 72,757 frames, 1,137 steps an epoch) and "
        "published the best epoch on the test set; to select on a held-out part instead, pass data.val_fraction=0.05")


def _authors_nyu(dataset: str, epochs: int, every: int, epochs_src: str, epochs_note: str = "") -> list[Setting]:
    """spec §4.1 as settings; ``epochs``/``every`` from §4.1 (NYU) or the paper (other hands)."""
    return [
        S("data.dataset", dataset, "spec"),
        S("data.preprocessing", "authors", "§4.1", "clip, integer slice, nearest resize, clamp, then warp"),
        S("data.batch_size", 64, "§4.1"),
        S("data.shuffle", True, "§4.1"),
        S("data.label_priors", False, "§4.1", "precomputed centres (nyu_center_train.mat style), as at test time"),
        S("data.val_fraction", 0.0, "§4.1", _ALL),
        S("model.backbone", "resnet50", "paper"),
        S("model.pretrained", True, "paper", "ImageNet weights (Table 8)"),
        S("model.input_size", 0, "spec", "176 for hands"),
        S("loss.variant", "authors", "§4.1", "terms are means; depth term plain |x|"),
        S("loss.alpha", 0.5, "§4.1"),
        S("loss.lam", 3.0, "§4.1"),
        S("loss.tau1", 1.0, "§4.1"),
        S("loss.surrounding", True, "§4.1"),
        S("optim.lr", 3.5e-4, "§4.1"),
        S("optim.weight_decay", 1e-4, "§4.1", "coupled L2, torch Adam"),
        S("optim.epochs", epochs, epochs_src, epochs_note),
        S("optim.decay_every", every, epochs_src, "" if epochs_src == "§4.1" else epochs_note),
        S("optim.decay_factor", 0.2, "§4.1"),
        S("optim.decay_schedule", "nyu-code", "§4.1", "StepLR.step(e) at the end of epoch e"),
        S("optim.freeze_bn", False, "§4.1", "BatchNorm in training mode"),
        S("augment.enabled", True, "§4.1"),
        S("augment.integer_draws", True, "§4.1", "randint for offsets and angle"),
        S("augment.jitter", 5.0, "§4.1", "randint(-5, 5) per box edge"),
        S("augment.rotation", 180.0, "§4.1", "randint(-180, 180) degrees"),
        S("augment.scale", [0.5, 1.5], "§4.1", "rand() + 0.5"),
        S("augment.scale_depth", True, "§4.1"),
        S("augment.noise", False, "§4.1", "their Gaussian depth noise is computed but never added"),
        S("augment.erase_prob", 0.5, "§4.1"),
        S("augment.erase_area", [0.02, 0.4], "§4.1"),
        S("augment.erase_min_aspect", 0.3, "§4.1"),
        S("augment.erase_noise", 1.0, "§4.1", "the patch gets += 1.0 * N(0, 1)"),
        S("trainer.seed", 12345, "§4.1"),
    ]


def _authors_itop(dataset: str, rotation: float, epochs: int, epochs_src: str, depth: bool = True,
                  epochs_note: str = "") -> list[Setting]:
    """spec §4.2 as settings (K2HPD: without the depth branch, the paper's epochs)."""
    out = [
        S("data.dataset", dataset, "spec"),
        S("data.preprocessing", "authors", "§4.2"),
        S("data.batch_size", 256, "§4.2"),
        S("data.shuffle", True, "§4.2"),
        S("data.label_priors", False, "§4.2", "boxes from bndbox.mat, as at test time"),
        S("data.val_fraction", 0.0, "§4.2", _ALL),
        S("model.backbone", "resnet50", "paper"),
        S("model.pretrained", True, "paper", "ImageNet weights (Table 8)"),
        S("model.input_size", 288, "§4.2", "288 for both views (the released test code and the paper)"),
        S("loss.variant", "authors", "§4.2"),
        S("loss.alpha", 1.0, "§4.2", "in-plane factor 1"),
        S("loss.lam", 3.0, "§4.2 log", "total = Cls + 3 x Reg in every epoch of the log behind 88.0 mAP, and "
                                       "the tested checkpoint is named RegFact_3; the released script says 5"),
        S("loss.tau1", 1.0, "§4.2"),
        S("loss.surrounding", True, "§4.2"),
        S("optim.lr", 3.5e-4, "§4.2"),
        S("optim.weight_decay", 1e-4, "§4.2"),
        S("optim.epochs", epochs, epochs_src, epochs_note),
        S("optim.decay_every", 10, "§4.2" if epochs_src == "§4.2" else "paper"),
        S("optim.decay_factor", 0.2, "§4.2"),
        S("optim.decay_schedule", "step", "§4.2", "StepLR.step(e) at the start of epoch e"),
        S("optim.freeze_bn", False, "§4.2"),
        S("augment.enabled", True, "§4.2"),
        S("augment.integer_draws", True, "§4.2"),
        S("augment.jitter", 15.0, "§4.2", "randint(-15, 15) per box edge"),
        S("augment.rotation", rotation, "§4.2", f"randint(-{rotation:g}, {rotation:g}) degrees"),
        S("augment.scale", [0.8, 1.2], "§4.2", "rand() * 0.4 + 0.8, in-plane only"),
        S("augment.scale_depth", False, "§4.2"),
        S("augment.noise", False, "§4.2"),
        S("augment.erase_prob", 0.5, "§4.2"),
        S("augment.erase_area", [0.02, 0.4], "§4.2"),
        S("augment.erase_min_aspect", 0.3, "§4.2"),
        S("augment.erase_noise", 0.2, "§4.2", "the patch gets += 0.2 * N(0, 1)"),
        S("trainer.seed", 12345, "a2j", "the NYU code's seed; the ITOP code's is not given"),
    ]
    if not depth:
        out = [s for s in out if s.key != "model.input_size"]
        out.append(S("model.input_size", 288, "paper", "288 for bodies"))
        out.append(S("model.depth", False, "paper", "2D labels only: no depth branch"))
    return out


def _paper_body(settings: list[Setting], rotation: float) -> list[Setting]:
    """The paper's body presets: where the paper gives no range, the authors' ITOP code's (spec §4.2);
    its "scaling for both in-plane and depth" scales a body's depth about the body's own depth
    (``a2j.data.augment.body_pivot``), so that image and depth agree, instead of moving it away."""
    why = "the paper gives no range for bodies: the authors' ITOP code's"
    return _with(settings,
                 S("data.batch_size", 256, "§4.2", "the paper gives no batch size: the authors' ITOP code's"),
                 S("augment.rotation", rotation, "§4.2", why),
                 S("augment.scale", [0.8, 1.2], "§4.2", why),
                 S("augment.jitter", 15.0, "§4.2", why),
                 S("augment.scale_depth", True, "paper", "in-plane and depth (the paper's text); a body's depth "
                   "about its own median depth, as a hand's about its centre"))


def _paper(dataset: str, epochs: int, every: int) -> list[Setting]:
    """The paper's text (spec §3/§4) — what a2j's presets were before the released code was read."""
    return [
        S("data.dataset", dataset, "spec"),
        S("data.preprocessing", "a2j", "a2j", "one affine warp, nearest: image and labels agree exactly"),
        S("data.batch_size", 64, "§4.1", "the paper does not give a batch size"),
        S("data.label_priors", False, "§4.1", "precomputed centres/boxes, as at test time"),
        S("data.val_fraction", 0.05, "a2j", _VAL),
        S("model.backbone", "resnet50", "paper"),
        S("model.pretrained", True, "paper"),
        S("model.input_size", 0, "spec", "176 hands, 288 bodies"),
        S("loss.variant", "paper", "paper", "terms summed over joints, averaged over the batch"),
        S("loss.alpha", 0.5, "paper"),
        S("loss.lam", 3.0, "paper"),
        S("loss.tau1", 1.0, "paper"),
        S("loss.tau2", 3.0, "paper"),
        S("optim.lr", 3.5e-4, "paper"),
        S("optim.weight_decay", 1e-4, "paper"),
        S("optim.epochs", epochs, "paper"),
        S("optim.decay_every", every, "paper"),
        S("optim.decay_factor", 0.1, "paper"),
        S("optim.decay_schedule", "step", "paper"),
        S("augment.integer_draws", False, "a2j", "the paper gives ranges, not integer draws"),
        S("augment.rotation", 180.0, "paper"),
        S("augment.scale", [0.5, 1.5], "paper"),
        S("augment.scale_depth", True, "paper", "in-plane and depth"),
        S("augment.jitter", 5.0, "§4.1", "the paper does not give the jitter"),
        S("augment.noise", True, "paper", "Gaussian noise with probability 0.5"),
        S("augment.noise_prob", 0.5, "paper"),
        S("augment.noise_sigma", 0.05, "a2j", "not given; 0.05 std = 1.4 mm on NYU, sensor-like: two-sided "
          "N(0, sigma) on every valid pixel, as the paper's text reads (the authors' unused code drew it one-sided on "
          "about 16 % of pixels)"),
        S("augment.erase_prob", 0.0, "paper", "random erasing is not in the paper"),
    ]


def _synth(dataset: str, root: str, size: int, batch: int, rotation: float, jitter: float) -> list[Setting]:
    why = "a small model that trains on a CPU in minutes (not a paper recipe)"
    return [
        S("data.dataset", dataset, "a2j", "the layout `a2j synth` writes"),
        S("data.root", root, "a2j", f"a folder of this name where you run it: `a2j synth --dataset {dataset} "
          f"--out {root}` writes it (or pass data.root=DIR)"),
        S("data.batch_size", batch, "a2j", why),
        S("data.num_workers", 2, "a2j", why),
        S("model.backbone", "resnet18", "a2j", why),
        S("model.pretrained", False, "a2j", "no download needed"),
        S("model.input_size", size, "a2j", why),
        S("optim.lr", 1e-3, "a2j", why),
        S("optim.epochs", 12, "a2j", why),
        S("optim.decay_every", 5, "a2j", why),
        S("augment.rotation", rotation, "a2j", "synthetic poses need less"),
        S("augment.scale", [0.9, 1.1], "a2j", "synthetic poses need less"),
        S("augment.jitter", jitter, "a2j", "synthetic poses need less"),
        S("trainer.checkpoint_every_n_steps", 100, "a2j", "short epochs"),
    ]


_HANDS_NOTE = ("the paper's count for this dataset; recipe otherwise the NYU code's (the nearest released), its "
               "x0.2 decay included: a2j's choice, so that these presets differ from the NYU recipe only where the "
               "paper gives a figure (the -paper presets decay x0.1 every 7 epochs, as the paper says)")
_PLACEHOLDER = ("not published: measured on the run's training subjects when it starts (data.stats_frames frames, "
                "seeded), printed and stored in the checkpoint; pass data.mean= data.std= to fix them")


def _with(settings: list[Setting], *changed: Setting) -> list[Setting]:
    """``settings`` with ``changed`` in place of the settings of the same keys (new keys appended)."""
    by_key = {c.key: c for c in changed}
    out = [by_key.pop(s.key, s) for s in settings]
    return out + list(by_key.values())


def _msra(settings: list[Setting]) -> list[Setting]:
    # MSRA ships no centre file (docs/datasets.md): its centres come from the labels.
    return _with(settings, S("data.label_priors", True, "spec", "MSRA ships no centre file: centres from the labels"),
                 S("data.mean", None, "spec", _PLACEHOLDER), S("data.std", None, "spec", _PLACEHOLDER),
                 S("data.cube_xy", None, "spec", "not published: a2j.data.specs holds a2j's choice, 100 mm (ICVL, "
                   "the same sensor, has 95 mm)"))

PRESETS: dict[str, list[Setting]] = {
    "nyu": _authors_nyu("nyu", 35, 10, "§4.1", "epoch indices 0-34"),
    "icvl": _authors_nyu("icvl", 17, 7, "paper", _HANDS_NOTE),
    "hands2017": _authors_nyu("hands2017", 17, 7, "paper", _HANDS_NOTE),
    # MSRA is not in the paper; it has ICVL's sensor and about its frame count: ICVL's schedule.
    "msra": _msra(_authors_nyu("msra", 17, 7, "a2j", "not in the paper; ICVL's schedule (same sensor, similar size)")),
    "itop-side": _authors_itop("itop-side", 45.0, 27, "§4.2"),
    "itop-top": _authors_itop("itop-top", 30.0, 27, "§4.2"),
    "k2hpd": _authors_itop("k2hpd", 45.0, 26, "paper", depth=False,
                           epochs_note="the paper's count; recipe otherwise the ITOP code's"),
    "nyu-paper": _paper("nyu", 34, 10),
    "icvl-paper": _paper("icvl", 17, 7),
    "hands2017-paper": _paper("hands2017", 17, 7),
    "msra-paper": _msra(_paper("msra", 17, 7)),
    "itop-side-paper": _paper_body(_paper("itop-side", 26, 10), 45.0),
    "itop-top-paper": _paper_body(_paper("itop-top", 26, 10), 30.0),
    "k2hpd-paper": _paper_body(_paper("k2hpd", 26, 10), 45.0) + [S("model.depth", False, "paper", "2D labels only")],
    # Synthetic data from `a2j synth` (NYU / ITOP layouts); their writers save the centre/box files.
    "synth-hand": _synth("nyu", "synth-hand", 128, 32, 30.0, 3.0),
    "synth-body": _synth("itop-side", "synth-body", 192, 16, 20.0, 5.0),
}


def preset_names() -> list[str]:
    return list(PRESETS)


def _key(name: str) -> str:
    key = name.strip().lower().replace("_", "-")
    if key not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return key


def provenance(name: str) -> list[Setting]:
    """The settings of preset ``name`` with their sources."""
    return list(PRESETS[_key(name)])


def preset_dict(name: str) -> dict[str, Any]:
    """The preset as the nested dict ``TrainConfig.from_dict`` reads, with ``name`` and a default run dir."""
    key = _key(name)
    values: dict[str, Any] = {"name": key}
    for s in PRESETS[key]:
        section, field = s.key.split(".")
        values.setdefault(section, {})[field] = list(s.value) if isinstance(s.value, list) else s.value
    values.setdefault("trainer", {}).setdefault("run_dir", f"runs/{key}")
    return values


def _cell(s: Setting | None) -> str:
    if s is None:
        return "·"
    v = s.value
    text = ", ".join(f"{x:g}" for x in v) if isinstance(v, list) else (str(v).lower() if isinstance(v, bool) else
                                                                        f"{v:g}" if isinstance(v, float) else str(v))
    return f"`{text}` {s.source}"


def provenance_markdown(names: list[str]) -> str:
    """A Markdown table: one row per setting, one column per preset, each cell ``value source``;
    then the notes. docs/training.md holds this text for the presets (a test keeps it current)."""
    rows: list[str] = []
    for n in names:
        rows += [s.key for s in PRESETS[_key(n)] if s.key not in rows]
    by = {n: {s.key: s for s in PRESETS[_key(n)]} for n in names}
    out = ["| setting | " + " | ".join(f"`{n}`" for n in names) + " |",
           "|---|" + "---|" * len(names)]
    for key in rows:
        out.append(f"| `{key}` | " + " | ".join(_cell(by[n].get(key)) for n in names) + " |")
    notes: list[str] = []
    for key in rows:
        seen: list[str] = []
        for n in names:
            s = by[n].get(key)
            if s is not None and s.note and s.note not in seen:
                seen.append(s.note)
        if seen:
            notes.append(f"- `{key}`: " + "; ".join(seen))
    return "\n".join(out + [""] + notes) + "\n"


#: The preset groups docs/training.md shows, in this order.
DOC_GROUPS = (
    ["nyu", "icvl", "hands2017", "msra", "itop-side", "itop-top", "k2hpd"],
    ["nyu-paper", "icvl-paper", "hands2017-paper", "msra-paper", "itop-side-paper", "itop-top-paper", "k2hpd-paper"],
    ["synth-hand", "synth-body"],
)
