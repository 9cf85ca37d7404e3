"""Train and run lerobot's own policies (``--policy lerobot:act|lerobot:diffusion|lerobot:smolvla``).

Everything model-side is lerobot's: the config class (``make_policy_config``), the policy built from
dataset metadata (``make_policy``), its pre/post-processors (normalisation with the stats of every
dataset the run uses, aggregated by lerobot), ``policy.forward`` for the loss and
``save_pretrained``/``from_pretrained`` for the checkpoint. This file only supplies the phase plans:
which datasets, mixed how, for how many steps, and the checkpoint/resume bookkeeping. The optimiser
is the policy's own preset (``optimizer_lr`` ... , settable through ``lerobot_overrides`` like any
other policy-config field); ``lr`` and ``augment`` of :class:`TrainConfig` apply to the bundled
policy only.

Offline: ACT and diffusion are built with ``pretrained_backbone_weights=None`` (torchvision weights
would come from the internet). SmolVLA loads the SmolVLM2 backbone from the Hub even to build an
untrained model, so it needs ``--pretrained`` pointing at a local SmolVLA checkpoint.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from hsr_curate.config import TrainConfig
from hsr_curate.data import Source
from hsr_curate.errors import DataError, HsrError
from hsr_curate.fsutil import atomic_dir

POLICY_TYPE = "lerobot"
_OFFLINE_KINDS = ("act", "diffusion")


def _policy_config(kind: str, config: TrainConfig):
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_policy_config

    if config.pretrained:
        try:
            cfg = PreTrainedConfig.from_pretrained(config.pretrained)
        except Exception as e:  # noqa: BLE001 - lerobot raises many types
            raise HsrError(
                f"{config.pretrained}: not a lerobot pretrained policy dir ({e.__class__.__name__})"
            ) from e
        cfg.pretrained_path = Path(config.pretrained)
        cfg.device = "cpu"
        return cfg
    if kind == "smolvla":
        raise HsrError(
            "lerobot:smolvla cannot be built offline: it loads the SmolVLM2 backbone from the Hub; "
            "pass --pretrained PATH to a local SmolVLA checkpoint (e.g. a downloaded lerobot/smolvla_base)"
        )
    kw: dict[str, Any] = {"device": "cpu", "push_to_hub": False}
    if kind == "act":
        kw |= {
            "pretrained_backbone_weights": None,
            "chunk_size": config.chunk,
            "n_action_steps": config.n_action_steps or config.chunk,
            "temporal_ensemble_coeff": config.temporal_ensemble,
        }
        if config.temporal_ensemble is not None:
            kw["n_action_steps"] = 1
    elif kind == "diffusion":
        kw |= {"pretrained_backbone_weights": None, "use_group_norm": True, "crop_shape": None}
    elif kind not in _OFFLINE_KINDS:
        kw = {"device": "cpu"}
    kw |= dict(config.lerobot_overrides)
    try:
        return make_policy_config(kind, **kw)
    except (ValueError, TypeError) as e:
        raise HsrError(f"train --policy lerobot:{kind}: {e}") from e


def _stats(srcs: dict[str, Source]) -> dict:
    from lerobot.datasets.compute_stats import aggregate_stats

    stats = [s.meta.stats for s in srcs.values() if s.meta.stats]
    if not stats:
        raise DataError(f"{next(iter(srcs.values())).root}/meta/stats.json: no dataset statistics")
    return aggregate_stats(stats)


def _phase_indices(sizes: list[int], weights: list[float], n: int, seed: int) -> np.ndarray:
    """``n`` indices into the concatenation of datasets of ``sizes``, each part drawn with its weight."""
    rng = np.random.default_rng(seed)
    w = np.asarray(weights, dtype=np.float64)
    part = rng.choice(len(sizes), size=n, p=w / w.sum())
    offsets = np.cumsum([0, *sizes])
    return np.array([offsets[p] + rng.integers(0, sizes[p]) for p in part], dtype=np.int64)


def _to_float_images(batch: dict, camera_keys: list[str]) -> dict:
    import torch

    for k in camera_keys:
        if k in batch and batch[k].dtype == torch.uint8:
            batch[k] = batch[k].to(torch.float32) / 255.0
    return batch


def train_lerobot(
    srcs,
    plans,
    config: TrainConfig,
    out: Path,
    work: Path,
    overwrite: bool,
    show_progress: bool,
    stop_after: int | None,
):
    """Run the phase plans with a lerobot policy; write a checkpoint ``load_checkpoint`` reads."""
    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from hsr_curate.console import progress, warn
    from hsr_curate.train.run_result import RunResult, describe_stages, short_segment_notes

    kind = config.policy.split(":", 1)[1]
    torch.manual_seed(config.seed)
    tgt = srcs["target"]
    pcfg = _policy_config(kind, config)
    stats = _stats(srcs)
    try:
        policy = make_policy(pcfg, ds_meta=tgt.meta)
    except ImportError as e:  # e.g. diffusion needs the 'diffusers' package (lerobot[diffusion])
        raise HsrError(f"train --policy {config.policy}: {e}") from e
    pre, post = make_pre_post_processors(
        pcfg,
        pretrained_path=config.pretrained,
        dataset_stats=stats,
        **({"preprocessor_overrides": {"device_processor": {"device": "cpu"}}} if config.pretrained else {}),
    )
    chunk = getattr(pcfg, "chunk_size", None) or getattr(pcfg, "horizon", None)  # ACT, smolvla / diffusion
    notes = short_segment_notes({n: s.episodes["length"].to_numpy() for n, s in srcs.items()}, chunk)
    for note in notes:
        warn(note)
    delta = resolve_delta_timestamps(pcfg, tgt.meta)
    datasets = {n: LeRobotDataset(s.repo_id, root=s.root, delta_timestamps=delta) for n, s in srcs.items()}
    cams = list(tgt.meta.camera_keys)
    ckpt = work / "checkpoints" / "last"
    step, saved_phase, log = 0, -1, []
    opt_state = None
    if (ckpt / "trainer.pt").is_file():
        saved = torch.load(ckpt / "trainer.pt", weights_only=False)
        policy.load_state_dict(saved["model"])
        step, saved_phase, log, opt_state = saved["step"], saved["stage"], saved["log"], saved["optimizer"]
    resumed = step or None
    bounds = np.cumsum([0] + [p.steps for p in plans])
    total, t0, done_here = int(bounds[-1]), time.perf_counter(), 0
    policy.train()
    with progress() as bar:
        task = bar.add_task(f"train {config.mode} ({config.policy})", total=total, completed=step, status="")
        for si, plan in enumerate(plans):
            lo, hi = int(bounds[si]), int(bounds[si + 1])
            if step >= hi:
                continue
            parts = [(datasets[n], w) for n, w in plan.parts if w > 0]
            concat = torch.utils.data.ConcatDataset([d for d, _ in parts])
            order = _phase_indices(
                [len(d) for d, _ in parts],
                [w for _, w in parts],
                plan.steps * config.batch_size,
                config.seed * 1000 + si,
            )
            order = order[(step - lo) * config.batch_size :]
            loader = torch.utils.data.DataLoader(
                concat, batch_size=config.batch_size, sampler=order.tolist(), num_workers=0
            )
            opt = pcfg.get_optimizer_preset().build(policy.get_optim_params())
            if opt_state is not None and saved_phase == si:
                opt.load_state_dict(opt_state)
            opt_state = None
            for batch in loader:
                batch = pre(_to_float_images(batch, cams))
                loss, _ = policy.forward(batch)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
                opt.step()
                step += 1
                done_here += 1
                log.append({"step": step, "stage": plan.name, "loss": round(loss.item(), 6)})
                if show_progress:
                    bar.update(task, completed=step, status=f"loss {loss.item():.4f}")
                stop = stop_after is not None and step >= stop_after and step < total
                if step % config.save_every == 0 or step == total or stop:
                    with atomic_dir(ckpt, overwrite=True) as tmp:
                        torch.save(
                            {
                                "model": policy.state_dict(),
                                "optimizer": opt.state_dict(),
                                "step": step,
                                "stage": si,
                                "log": log,
                            },
                            tmp / "trainer.pt",
                        )
                if stop:
                    break
            if stop_after is not None and step >= stop_after and step < total:
                break
    secs = time.perf_counter() - t0
    result = RunResult(
        out=out,
        mode=config.mode,
        policy=config.policy,
        total_steps=step,
        stages=describe_stages(plans, {n: len(d) for n, d in datasets.items()}, srcs),
        final_loss=log[-1]["loss"] if log else None,
        samples_per_s=done_here * config.batch_size / max(secs, 1e-9),
        resumed_from=resumed,
        config=config.model_dump(mode="json"),
        notes=notes,
    )
    if step >= total:
        policy.eval()
        with atomic_dir(out, overwrite=overwrite) as tmp:
            policy.save_pretrained(tmp)
            pre.save_pretrained(tmp)
            post.save_pretrained(tmp)
            meta = {
                "type": POLICY_TYPE,
                "policy_type": kind,
                "format_version": 1,
                "state_key": tgt.key("state"),
                "camera_keys": cams,
                "train": {"mode": config.mode, "seed": config.seed},
            }
            (tmp / "policy.json").write_text(json.dumps(meta, indent=2))
            (tmp / "normalization.json").write_text(json.dumps(_jsonable(stats), indent=2))
            (tmp / "train_log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    return result


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if hasattr(x, "tolist"):
        return x.tolist()
    return x


class LerobotPolicy:
    """The sim's ``Policy`` protocol over a lerobot policy and its processors."""

    def __init__(self, policy, pre, post, state_key: str, camera_keys: list[str]) -> None:
        self.policy, self.pre, self.post = policy, pre, post
        self.state_key, self.camera_keys = state_key, camera_keys

    def reset(self) -> None:
        self.policy.reset()

    def act(self, obs: dict[str, np.ndarray], instruction: str) -> np.ndarray:
        import torch

        batch: dict[str, Any] = {
            self.state_key: torch.as_tensor(np.asarray(obs[self.state_key], np.float32))[None]
        }
        for k in self.camera_keys:
            if k not in obs:
                raise HsrError(f"observation has no camera '{k}' (keys: {sorted(obs)})")
            batch[k] = torch.from_numpy(np.ascontiguousarray(obs[k])).permute(2, 0, 1)[None].float() / 255.0
        batch["task"] = [instruction]
        with torch.no_grad():
            action = self.policy.select_action(self.pre(batch))
        return np.asarray(self.post(action)[0].cpu().numpy(), dtype=np.float32)


def load_checkpoint(path: str | Path) -> LerobotPolicy:
    """Entry point for ``hsr_curate.sim.policy.load_policy`` (``policy.json`` type "lerobot")."""
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    path = Path(path)
    pj = path / "policy.json"
    if not pj.is_file():
        raise DataError(f"{pj}: checkpoint has no policy.json")
    meta = json.loads(pj.read_text())
    if meta.get("type") != POLICY_TYPE or "policy_type" not in meta:
        raise DataError(f"{pj}: expected type 'lerobot' with a 'policy_type' field")
    policy = get_policy_class(meta["policy_type"]).from_pretrained(str(path))
    policy.eval()
    pre, post = make_pre_post_processors(
        policy.config,
        pretrained_path=str(path),
        preprocessor_overrides={"device_processor": {"device": "cpu"}},
    )
    return LerobotPolicy(policy, pre, post, meta["state_key"], list(meta["camera_keys"]))
