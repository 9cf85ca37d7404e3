"""Typed stage configurations and the one place the paper's defaults live.

Every stage has a pydantic model here. A run's configuration is resolved in layers, later winning:
the model's defaults (the paper's numbers) → a preset (``bench --preset``) → a YAML file
(``--config run.yaml``, either flat or with one section per stage, e.g. ``cluster: {k: 12}``; an
unknown key is an error) → explicit CLI flags (flags default to ``None`` so an unset flag never
overrides the file).
"""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hsr_curate.errors import ConfigError, HsrError

# ---- The paper's settings (HSR, §IV–V). Change them here and nowhere else. -----------------------
PAPER_K = 10  # number of skills
PAPER_ALPHA = 0.6  # weight of normalised validation loss in C(s)
PAPER_BETA = 0.8  # weight of normalised horizon in C(s)
PAPER_CANDIDATES = 10  # candidate plans proposed by the planner
PAPER_TOP_EPISODES = 0.10  # M: fraction of prior episodes kept per subtask by language
PAPER_KEEP_FRAMES = 0.30  # F: fraction of D_lang frames kept after behaviour rerank
PAPER_VAL_FRACTION = 0.2  # held-out fraction of prior episodes for scoring
PAPER_TARGET_DEMOS = 5  # demonstrations per target task
PAPER_RANDOM_FRACTION = 0.10  # the Random baseline's share of the prior

# ---- The baselines' own published settings (docs/BASELINES.md says where each comes from). --------
BR_THRESHOLD = 0.75  # Behavior Retrieval: min-max normalised similarity cut (authors' low-dim runs)
FR_FRACTION = 0.10  # FlowRetrieval: share of prior frames kept (retrieve script's default)
IWR_FRACTION = 0.10  # IWR: share of prior frames kept by importance weight (FR's rule; see BASELINES.md)
STRAP_TOP_K = 100  # STRAP: sub-trajectory matches, split evenly over the target's segments
STRAP_MIN_LENGTH = 20  # STRAP: minimum segment length (frames)
STRAP_STOP_SPEED = 0.1  # STRAP: end-effector L1 speed (units/s) below which it has stopped (5e-3 at 20 Hz)

DEFAULT_SEED = 0
# A subtask is "assigned" to its nearest skill only at this cosine (skill features) or above; below
# it ``plan`` flags the subtask. On the embedded benchmark's skills every member instruction scores
# >= 0.85 and every target subtask >= 0.88, while free-form subtasks with no such skill ("rinse the
# cup", "unzip the bag") score 0.1-0.45 and near misses ("unplug the kettle" -> turn off stove) 0.6-0.7.
SKILL_MATCH_MIN = 0.7
# Below this best cosine similarity a retrieval query "matches nothing" in the prior (MiniLM:
# unrelated instructions score about 0-0.2).
LANG_MIN_SIMILARITY = 0.25


class StageConfig(BaseModel):
    """Base for stage configs: unknown keys are an error, so a typo in YAML is caught."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    #: name of this stage's section in a YAML file
    section: str = Field(default="", exclude=True, repr=False)
    #: whether this stage reads only its own section / fields of a config file: a stage that builds
    #: the other stages' configs itself (bench) would otherwise silently ignore their sections
    reads_only_own_keys: ClassVar[bool] = False
    #: per ``obs`` kind, the defaults that replace the fields' own when ``obs`` is that kind (and the
    #: field is not set); ``--help`` prints them beside each field's default
    obs_defaults: ClassVar[dict[str, dict[str, Any]]] = {}


def config_default(cls: type[StageConfig], name: str) -> Any:
    """The default of ``cls.name``: for the dataclasses that mirror a config's fields, so that each
    default is written once (here) and read everywhere else."""
    field = cls.model_fields[name]
    return field.default_factory() if field.default_factory is not None else field.default


class EmbedderConfig(StageConfig):
    model: str | None = Field(
        default=None, description="Text embedder: name or local path (default: the bundled MiniLM)."
    )
    batch_size: int = Field(default=256, ge=1, description="Instructions embedded per batch.")
    cache_dir: Path | None = Field(
        default=None, description="Embedding cache (default: the cache root's embeddings/)."
    )


class EngineConfig(StageConfig):
    """Where shard jobs run (``--engine``): in this process, or on Ray Data workers (issue #8).

    Results are identical on both engines; ``shard_frames`` fixes the shard plan and therefore
    what a resumed run can reuse.
    """

    name: Literal["local", "ray"] = Field(
        default="local", description="Where shard jobs run; results are identical."
    )
    workers: int | None = Field(
        default=None, ge=1, description="ray: concurrent tasks (default: all CPUs of the cluster)."
    )
    address: str | None = Field(
        default=None, description="ray: existing cluster ('auto', 'ray://host:10001'; default: local)."
    )
    shard_frames: int = Field(default=65536, ge=1, description="Frames per shard.")
    features: Path | None = Field(
        default=None,
        description="Latent store (from `encode --features`) to reuse "
        "(default: the cache root's features/<prior+encoder hash>).",
    )
    remote_base: str | None = Field(
        default=None, description="Workers read data files under this URL (hf://datasets/o/n@rev, s3://...)."
    )


class ClusterConfig(StageConfig):
    section: str = Field(default="cluster", exclude=True, repr=False)
    k: Annotated[int, Field(ge=1)] | Literal["auto"] = Field(
        default=PAPER_K, description="Number of skills, or 'auto' (silhouette)."
    )
    k_range: tuple[int, int] = Field(default=(4, 20), description="K tried by --k auto: MIN,MAX.")
    seed: int = Field(default=DEFAULT_SEED, description="K-means seed.")
    restarts: int = Field(default=10, ge=1, description="K-means restarts (the best inertia wins).")
    weight_by_episodes: bool = Field(
        default=False, description="Weight K-means points by their episode count."
    )
    features: Literal["skill", "plain"] = Field(
        default="skill",
        description="Instruction features: skill (verb phrase, objects masked) or plain (the paper's).",
    )
    embedder: EmbedderConfig = Field(default_factory=EmbedderConfig)
    engine: EngineConfig = Field(default_factory=EngineConfig)


ObsKind = Literal["image", "lowdim"]

#: The low-dimensional policy's training defaults, where they differ from the image policy's (the
#: field defaults below). An MLP on object state wants bigger batches, a higher learning rate and
#: more (cheap) steps; measured on the embedded benchmark's BC-on-target-demos check
#: (docs/RESULTS.md, "Benchmark validity"), never on a retrieval method's result.
LOWDIM_TRAIN_DEFAULTS: dict[str, Any] = {
    "batch_size": 256,
    "lr": 3e-3,
    "chunk": 8,
    "layers": 3,
    # 2000 + 2000: the steps of the BC calibration (benchmarks/bench_validity.py, docs/RESULTS.md),
    # chosen before the comparison; bench --preset paper-cpu takes ~2 h with them on the record's
    # 2 cores (124.6 min measured), over the 90-minute target (docs/RESULTS.md section 2)
    "pretrain_steps": 2000,
    "finetune_steps": 2000,
    "use_images": False,
}
#: the scoring policy is the train stage's (its steps default is the same for both inputs)
LOWDIM_SCORE_DEFAULTS: dict[str, Any] = {k: LOWDIM_TRAIN_DEFAULTS[k] for k in ("batch_size", "use_images")}


def _obs_defaults(data: Any, tables: dict[str, dict[str, Any]]) -> Any:
    """Fill the defaults of ``tables[obs]`` (``StageConfig.obs_defaults``) for keys the caller did not set."""
    if isinstance(data, dict) and data.get("obs") in tables:
        data = {**tables[data["obs"]], **data}
    return data


class ScoreConfig(StageConfig):
    obs_defaults: ClassVar[dict[str, dict[str, Any]]] = {"lowdim": LOWDIM_SCORE_DEFAULTS}

    section: str = Field(default="score", exclude=True, repr=False)
    val_fraction: float = Field(
        default=PAPER_VAL_FRACTION, gt=0, lt=1, description="Held-out share of each skill's episodes."
    )
    # C(s) = exp(-α L~ - β H~) stays in (0, 1]
    alpha: float = Field(default=PAPER_ALPHA, ge=0, description="Weight of the normalised validation loss.")
    beta: float = Field(default=PAPER_BETA, ge=0, description="Weight of the normalised horizon.")
    seed: int = Field(default=DEFAULT_SEED, description="Seed (split, init, sampling).")
    steps: int = Field(default=2000, ge=1, description="Training steps on the train split.")
    policy: str = Field(default="bundled", description="Policy to train (bundled).")
    obs: ObsKind = Field(
        default="image",
        description="Scoring policy inputs: image or lowdim (object state; its own defaults apply).",
    )
    # added by score (additive): the finetune's batch size and image use
    batch_size: int = Field(default=64, ge=1, description="Batch size.")
    use_images: bool = Field(default=True, description="Feed camera images.")
    include_failures: bool = Field(
        default=False, description="Train and validate on episodes whose success flag is false too."
    )
    engine: EngineConfig = Field(default_factory=EngineConfig)  # instruction embeddings only

    @model_validator(mode="before")
    @classmethod
    def _lowdim(cls, data: Any) -> Any:
        return _obs_defaults(data, cls.obs_defaults)


#: the openai planner's endpoint and model when neither the config nor $OPENAI_BASE_URL names one
OPENAI_BASE_URL = "https://api.openai.com/v1"
OPENAI_MODEL = "gpt-4o-mini"


class PlanConfig(StageConfig):
    section: str = Field(default="plan", exclude=True, repr=False)
    planner: Literal["openai", "local", "rules"] = Field(
        default="rules", description="rules (offline, deterministic), openai or local."
    )
    candidates: int = Field(default=PAPER_CANDIDATES, ge=1, description="Candidate plans to propose.")
    mode: Literal["llm", "llm+skills", "hsr"] = Field(
        default="hsr", description="Plan scoring: llm, llm+skills or hsr."
    )
    base_url: str | None = Field(
        default=None,
        description=f"OpenAI-compatible base URL (…/v1; default: $OPENAI_BASE_URL, else {OPENAI_BASE_URL}).",
    )
    model: str | None = Field(
        default=None, description=f"LLM name (openai; default: {OPENAI_MODEL}) or local model path (local)."
    )
    api_key_env: str = Field(default="OPENAI_API_KEY", description="Env var holding the API key (openai).")
    timeout_s: float = Field(default=60.0, gt=0, description="Seconds per LLM request.")
    retries: int = Field(default=3, ge=0, description="Retries of a failed LLM request.")
    temperature: float = Field(default=0.7, description="LLM sampling temperature.")
    seed: int = Field(default=DEFAULT_SEED, description="LLM sampling seed.")
    min_skill_similarity: float = Field(
        default=SKILL_MATCH_MIN,
        ge=-1,
        le=1,
        description="Flag subtasks whose nearest skill is below this similarity.",
    )
    embedder: EmbedderConfig = Field(default_factory=EmbedderConfig)


class VisionConfig(StageConfig):
    """Frame encoders of Flow Retrieval (optical-flow VAE) and STRAP's image features (image VAE).

    Both are small CNN VAEs trained on the prior's frames of one camera. Frames are resized to
    ``frame_size`` (flow is computed there) and the encoders read a ``grid × grid`` map.
    """

    camera: str | None = Field(
        default=None,
        description="flow / strap images: camera (images.image or a dataset key; default: the first).",
    )
    frame_size: int = Field(default=64, ge=16, description="Frames are resized to SIZE x SIZE.")
    grid: int = Field(default=16, ge=4, multiple_of=4, description="Side of the map the encoders read.")
    flow_method: Literal["dis", "farneback"] = Field(
        default="dis", description="OpenCV's classical dense flow (no weights): dis or farneback."
    )
    flow_horizon_s: float = Field(
        default=0.4, gt=0, description="Flow from o_t to o_t+h, in seconds (FR's 8 frames at 20 Hz)."
    )
    latent: int = Field(default=16, ge=2, description="VAE latent dimension.")
    kl_weight: float = Field(default=1e-4, ge=0, description="VAE KL weight (FR's flow VAE).")
    epochs: int = Field(default=5, ge=1, description="VAE training epochs.")
    batch_size: int = Field(default=256, ge=1, description="VAE batch size.")
    lr: float = Field(default=1e-3, gt=0, description="VAE learning rate.")
    max_train_frames: int = Field(
        default=20_000, ge=1, description="Seeded sample of the prior the VAE trains on."
    )


class RetrieveConfig(StageConfig):
    section: str = Field(default="retrieve", exclude=True, repr=False)
    method: str = Field(default="hsr", description="hsr | random | all | language | br | iwr | strap | flow")
    top_episodes: float = Field(
        default=PAPER_TOP_EPISODES, gt=0, description="M: fraction (<=1) or count (>1) per subtask."
    )
    keep_frames: float = Field(
        default=PAPER_KEEP_FRAMES, gt=0, le=1, description="F: fraction of D_lang frames kept by rerank."
    )
    random_fraction: float = Field(
        default=PAPER_RANDOM_FRACTION, gt=0, le=1, description="random: share of the prior kept."
    )
    seed: int = Field(default=DEFAULT_SEED, description="Seed (VAE init, sampling).")
    no_copy: bool = Field(default=False, description="Write only the manifest and summary.")
    decompose: bool = Field(
        default=True, description="Query with the plan's subtasks (off: the full instruction)."
    )
    rerank: bool = Field(
        default=True, description="Rerank by behaviour (off: stop after the language stage)."
    )
    vae_latent: int = Field(default=16, ge=1, description="Behaviour VAE latent dimension.")
    vae_kl_weight: float = Field(default=1e-3, ge=0, description="Behaviour VAE KL weight.")
    vae_epochs: int = Field(default=20, ge=1, description="Behaviour VAE training epochs.")
    vae_use_images: bool = Field(default=False, description="Behaviour VAE reads camera images too.")
    vae_hidden: int = Field(default=256, ge=8, description="Behaviour VAE hidden width.")
    vae_batch_size: int = Field(default=512, ge=1, description="Behaviour VAE batch size.")
    vae_lr: float = Field(default=1e-3, gt=0, description="Behaviour VAE learning rate.")
    vae_max_train_frames: int = Field(
        default=500_000, ge=1, description="Subsample of the prior the behaviour VAE trains on."
    )
    # frame-level baselines (br, iwr, strap, flow): each paper's own selection rule by default;
    # "rerank" keeps HSR's D_rerank frame count, "matched" HSR's training frames |D_lang| + |D_rerank|;
    # budget_frames (a number) overrides both
    budget: Literal["paper", "rerank", "matched"] = Field(
        default="paper",
        description="br/iwr/strap/flow: paper (each paper's rule) | rerank (HSR's |D_rerank|) | "
        "matched (HSR's |D_lang| + |D_rerank|).",
    )
    budget_frames: int | None = Field(
        default=None, ge=1, description="br/iwr/strap/flow: this many frames (overrides --budget)."
    )
    br_threshold: float = Field(
        default=BR_THRESHOLD, ge=0, le=1, description="br: min-max normalised similarity cut."
    )
    flow_fraction: float = Field(
        default=FR_FRACTION, gt=0, le=1, description="flow: share of prior frames kept."
    )
    iwr_fraction: float = Field(
        default=IWR_FRACTION, gt=0, le=1, description="iwr: share of prior frames kept."
    )
    strap_top_k: int = Field(
        default=STRAP_TOP_K,
        ge=1,
        description="strap: sub-trajectory matches, split over the target's segments.",
    )
    strap_min_length: int = Field(
        default=STRAP_MIN_LENGTH, ge=1, description="strap: minimum segment length (frames)."
    )
    strap_stop_speed: float = Field(
        default=STRAP_STOP_SPEED,
        ge=0,
        description="strap: end-effector L1 speed (units/s) below which it has stopped.",
    )
    strap_eef_dims: tuple[int, ...] = Field(
        default=(0, 1, 2), description="strap: end-effector position inside the canonical state."
    )
    strap_features: Literal["vae", "images"] = Field(
        default="vae", description="strap: vae (behaviour latents) | images (image VAE)."
    )
    min_similarity: float = Field(
        default=LANG_MIN_SIMILARITY, description="A plan subtask under this best cosine 'matches nothing'."
    )
    skill_gate: bool = Field(
        default=True, description="Rank each subtask over its skill's episodes (off: over all episodes)."
    )
    include_failures: bool = Field(
        default=False, description="Keep episodes whose success flag is false in the candidate pool."
    )
    vision: VisionConfig = Field(default_factory=VisionConfig)
    embedder: EmbedderConfig = Field(default_factory=EmbedderConfig)
    engine: EngineConfig = Field(default_factory=EngineConfig)


class TrainConfig(StageConfig):
    obs_defaults: ClassVar[dict[str, dict[str, Any]]] = {"lowdim": LOWDIM_TRAIN_DEFAULTS}

    section: str = Field(default="train", exclude=True, repr=False)
    mode: Literal["two-stage", "cotrain", "bc"] = Field(
        default="two-stage", description="two-stage, cotrain or bc."
    )
    policy: str = Field(
        default="bundled", description="bundled, lerobot:act, lerobot:diffusion or lerobot:smolvla."
    )
    obs: ObsKind = Field(
        default="image",
        description="Bundled policy inputs: image (cameras + state; the GPU path) or lowdim "
        "(state + observation.environment_state; fast on a CPU; its own defaults apply).",
    )
    pretrain_steps: int = Field(default=1500, ge=0, description="Steps of stage 1 (and part of the total).")
    finetune_steps: int = Field(default=1500, ge=0, description="Steps of stage 2 (and part of the total).")
    batch_size: int = Field(default=64, ge=1, description="Batch size.")
    lr: float = Field(default=3e-4, gt=0, description="Learning rate.")
    chunk: int = Field(default=10, ge=1, description="Actions predicted per step.")
    hidden: int = Field(
        default=256, ge=8, description="Width of the bundled policy's MLP head (new runs only)."
    )
    layer_norm: bool = Field(
        default=False, description="lowdim: LayerNorm after each hidden layer (new runs only)."
    )
    layers: int = Field(default=2, ge=1, description="lowdim: hidden layers of the MLP (new runs only).")
    target_ratio: float = Field(
        default=0.5, ge=0, le=1, description="Share of each batch drawn from the target."
    )
    # two-stage: what stage 1 pretrains on (d_lang, as in the paper's sim runs; rerank = D_rerank,
    # the top ~3% of prior frames, the paper's real-robot recipe) and what stage 2 finetunes on
    pretrain_on: Literal["lang", "rerank"] = Field(
        default="lang", description="two-stage stage 1: lang (D_lang) or rerank (D_rerank)."
    )
    # how retrieved frames are labelled in a stage that mixes them with the target (finetune,
    # co-train): as the target task, the way retrieval methods train a policy for the target
    # (BR, FR, STRAP train task-specific policies), or with their own prior instructions; auto:
    # target for a single-task target, own for a multi-task one
    retrieved_task: Literal["auto", "target", "own"] = Field(
        default="auto",
        description="Retrieved frames trained beside the target: as the target task ('target'), with "
        "their own instructions ('own'), or auto (target for a single-task target).",
    )
    # where the labels of a retrieved frame's action chunk come from. Frame-level retrieval (HSR's
    # rerank, BR, IWR, FR) keeps many short segments of prior episodes; a subset holds each as its
    # own episode, so a chunk that starts near a segment's end is masked past it. ``source`` reads the
    # chunk's later actions from the prior episode the segment was cut from (those frames are never
    # sampled as observations), as a frame's demonstrated future is in the prior
    retrieved_actions: Literal["segment", "source"] = Field(
        default="segment",
        description="A retrieved frame's action-chunk labels: segment (masked past its segment's end, "
        "as the written subset holds it) or source (the prior episode it was cut from; reads the "
        "prior that retrieval.json names; bundled policy).",
    )
    finetune_on: Literal["target+rerank", "target+lang", "target"] = Field(
        default="target+rerank", description="two-stage stage 2: target+rerank, target+lang or target."
    )
    seed: int = Field(default=DEFAULT_SEED, description="Seed (init, sampling, augmentation).")
    # added by the trainer (additive): checkpointing, the bundled model's inputs, execution, init
    save_every: int = Field(default=500, ge=1, description="Checkpoint every N steps.")
    augment: bool = Field(default=True, description="Random-shift image augmentation.")
    shift_pad: int = Field(
        default=4, ge=1, description="Random-shift range: pixels each side (at image_size)."
    )
    state_noise: float = Field(
        default=0.0, ge=0, description="Gaussian noise on normalised state inputs (lowdim)."
    )
    image_size: int = Field(default=64, ge=8, description="Camera images are resized to SIZE x SIZE.")
    encoder: Literal["film", "spatial_softmax"] = Field(
        default="film", description="Bundled image encoder: film or spatial_softmax (new runs only)."
    )
    coord_conv: bool = Field(default=False, description="spatial_softmax: x/y coordinate input channels.")
    use_images: bool = Field(
        default=True, description="Feed camera images (off: state + language only, fast)."
    )
    n_action_steps: int | None = Field(
        default=None, description="Open-loop steps per predicted chunk (default: chunk // 2)."
    )
    temporal_ensemble: float | None = Field(
        default=None, description="ACT-style ensembling coefficient (default: open-loop)."
    )
    pretrained: str | None = Field(
        default=None, description="Checkpoint dir to start from (bundled) or lerobot pretrained path."
    )
    threads: int | None = Field(
        default=None, ge=1, description="Torch threads (default: torch's); fixes the low bits."
    )
    lerobot_overrides: dict[str, Any] = Field(
        default_factory=dict,
        description="Extra lerobot policy-config fields, a YAML mapping ('{n_heads: 4}').",
    )

    @model_validator(mode="before")
    @classmethod
    def _lowdim(cls, data: Any) -> Any:
        return _obs_defaults(data, cls.obs_defaults)


CameraSet = Literal["both", "image", "none"]


class GenerateConfig(StageConfig):
    """``sim generate``: scripted-expert demos of the embedded benchmark, written as LeRobot v3."""

    section: str = Field(default="generate", exclude=True, repr=False)
    suite: str = Field(default="prior", description="prior or targets.")
    episodes_per_task: int = Field(default=20, ge=1, description="Expert episodes per task.")
    seed: int = Field(default=DEFAULT_SEED, description="Run seed (episode layouts derive from it).")
    image_size: int = Field(default=64, ge=8, le=256, description="Camera images are SIZE x SIZE.")
    video: bool = Field(default=False, description="Store cameras as video.")
    cameras: CameraSet = Field(
        default="both",
        description="Camera features: both, image (third-person only) or none (no rendering).",
    )
    workers: int = Field(default=1, ge=1, description="Rollout processes (1: in-process).")
    tasks: list[str] | None = Field(default=None, description="Task names (default: all).")
    repo_id: str | None = Field(default=None, description="repo_id recorded in the dataset.")
    max_attempts: int = Field(
        default=10, ge=1, description="Expert tries per episode before generation fails."
    )


class SimEvalConfig(StageConfig):
    """``sim eval``: closed-loop rollouts of a policy (the benchmark's success metric)."""

    section: str = Field(default="eval", exclude=True, repr=False)
    suite: str = Field(
        default="targets",
        description="prior, targets, or a LIBERO suite (libero_10, libero_90: extra 'libero').",
    )
    tasks: list[str] | None = Field(
        default=None, description="Task names (LIBERO: names or indices; default: all)."
    )
    episodes: int = Field(default=50, ge=1, description="Episodes per task and seed.")
    seeds: list[int] = Field(default_factory=lambda: [0, 1, 2], min_length=1, description="Evaluation seeds.")
    image_size: int | None = Field(
        default=None, ge=8, description="Camera size the policy was trained on (default 64; LIBERO 256)."
    )
    max_steps: int | None = Field(
        default=None,
        ge=1,
        description="Step limit (default 120 per subtask; LIBERO: lerobot's per-suite limit).",
    )
    num_envs: int = Field(
        default=1,
        ge=1,
        description="Environments stepped in lockstep with one batched policy forward (same per-episode "
        "outcomes as 1).",
    )


class PublishConfig(StageConfig):
    """``publish``: how a retrieved subset goes to the Hub (the subset and ``--repo-id`` are the verb's)."""

    section: str = Field(default="publish", exclude=True, repr=False)
    license: str = Field(default="apache-2.0", description="License id for the card.")
    private: bool = Field(default=False, description="Create the repo private.")
    branch: str | None = Field(default=None, description="Push to this branch (created if missing).")
    tag: str | None = Field(default=None, description="Also tag the commit (besides the LeRobot version).")
    endpoint: str | None = Field(
        default=None, description="Hub URL (default: $HF_ENDPOINT or huggingface.co)."
    )


class SimShowConfig(StageConfig):
    """``sim show``: a captioned strip of frames from one expert rollout, to see what a task is."""

    section: str = Field(default="show", exclude=True, repr=False)
    suite: str = Field(default="targets", description="prior or targets.")
    frames: int = Field(default=6, ge=2, description="Frames in the strip (first to last step).")
    seed: int = Field(default=DEFAULT_SEED, description="Layout seed.")
    image_size: int = Field(default=128, ge=8, description="Frame size in pixels.")


class BenchConfig(StageConfig):
    """The paper's experiment on the embedded benchmark (every method x target x seed).

    ``preset`` picks documented sizes (:data:`BENCH_PRESETS`); explicit keys override it. Training
    sizes left at None take the train stage's defaults for ``obs`` (one place: ``TrainConfig``).
    """

    reads_only_own_keys: ClassVar[bool] = True

    section: str = Field(default="bench", exclude=True, repr=False)
    suite: str = Field(default="targets", description="Target suite.")
    tasks: list[str] | None = Field(
        default=None, description="Target task names (default: every task of the suite)."
    )
    methods: list[str] = Field(
        default_factory=lambda: ["bc", "random", "all", "language", "br", "iwr", "strap", "hsr"],
        description="bc, random, all, language, flow, strap, br, iwr, hsr, ablations (hsr-plan-llm, "
        "hsr-no-rerank, hsr-F0.5, br-matched, hsr-source-actions, ...), oracle or oracle-first.",
    )
    seeds: list[int] = Field(
        default_factory=lambda: config_default(SimEvalConfig, "seeds"), description="Training/eval seeds."
    )
    episodes: int = Field(
        default=config_default(SimEvalConfig, "episodes"),
        ge=1,
        description="Evaluation rollouts per task and seed.",
    )
    prior_episodes_per_task: int = Field(
        default=config_default(GenerateConfig, "episodes_per_task"),
        ge=2,
        description="Generated prior demos per task.",
    )
    target_demos: int = Field(default=PAPER_TARGET_DEMOS, ge=1, description="Demonstrations per target task.")
    image_size: int = Field(
        default=config_default(GenerateConfig, "image_size"),
        ge=8,
        le=256,
        description="Camera size of the generated datasets.",
    )
    cameras: CameraSet = Field(
        default=config_default(GenerateConfig, "cameras"),
        description="Camera features of generated data: both, image or none.",
    )
    obs: ObsKind = Field(
        default=config_default(TrainConfig, "obs"),
        description="Policy inputs: image (cameras) or lowdim (state + object state).",
    )
    data_seed: int = Field(default=DEFAULT_SEED, description="Seed of the generated data and of retrieval.")
    workers: int = Field(
        default=config_default(GenerateConfig, "workers"), ge=1, description="Processes for data generation."
    )
    jobs: int = Field(default=1, ge=1, description="Processes training/evaluating cells side by side.")
    num_envs: int = Field(
        default=config_default(SimEvalConfig, "num_envs"),
        ge=1,
        description="Environments per batched evaluation.",
    )
    threads: int = Field(
        default=2, ge=1, description="Torch/faiss threads of the main process (retrieval, skills)."
    )
    cell_threads: int = Field(default=1, ge=1, description="Torch threads per cell (training + evaluation).")
    score_steps: int | None = Field(
        default=None, ge=1, description="score's training steps (default: score's for obs)."
    )
    pretrain_steps: int | None = Field(
        default=None, ge=0, description="Stage 1 steps (default: train's for obs)."
    )
    finetune_steps: int | None = Field(
        default=None, ge=0, description="Stage 2 steps (default: train's for obs)."
    )
    batch_size: int | None = Field(
        default=None, ge=1, description="Training batch size (default: train's for obs)."
    )
    retrieved_task: Literal["auto", "target", "own"] | None = Field(
        default=None, description="Retrieved frames beside the target: auto, target or own (see train)."
    )
    encoder: Literal["film", "spatial_softmax"] = Field(
        default=config_default(TrainConfig, "encoder"),
        description="Bundled policy image encoder: film | spatial_softmax.",
    )
    planner: Literal["openai", "local", "rules"] = Field(
        default=config_default(PlanConfig, "planner"), description="rules | openai | local"
    )
    ablations: bool = Field(
        default=False, description="Also run every named ablation (hsr_curate.bench.variants)."
    )
    max_targets: int | None = Field(
        default=None, ge=1, description="Keep only the first N targets of the suite."
    )
    prior: Path | None = Field(default=None, description="Use this prior dataset instead of generating one.")
    # the paper adapts a pretrained VLA; this is the embedded benchmark's stand-in for one
    base_policy: Literal["none", "prior"] | Path = Field(
        default="none",
        description="none: cells train from scratch; prior: every cell starts from one policy trained "
        "on the whole prior under its own instructions (no target demos); or a bundled checkpoint "
        "dir (`train --out`) every cell starts from (write ./prior for a dir named prior).",
    )
    base_steps: int = Field(
        default=8000, ge=1, description="--base-policy prior: training steps of the base policy."
    )


#: Paper-CPU: the paper's whole protocol (10 targets x every method and plan ablation x 3 seeds x
#: 50 rollouts, 5 target demos, 20 prior demos per task) on object state: ~2 h on the record's 2
#: cores (a 2-core AMD EPYC), ~40 min per seed, ~5 h on a 3x slower CPU (docs/RESULTS.md sections 2, 5).
PAPER_CPU_METHODS = [
    "bc", "random", "all", "language", "flow", "strap", "br", "iwr", "hsr",
    "hsr-plan-llm", "hsr-plan-llm+skills", "hsr-plan-human", "oracle",
]  # fmt: skip
# the protocol's values are written here, not taken from the stage defaults: a frozen benchmark
# keeps its cells (and the run on record) when a stage's default changes
_PAPER_CPU: dict[str, Any] = {
    "methods": PAPER_CPU_METHODS,
    "seeds": [0, 1, 2],
    "episodes": 50,
    "prior_episodes_per_task": 20,
    "obs": "lowdim",
    "cameras": "image",  # FR computes optical flow on the third-person camera; the policy reads none
    "workers": 2,
    "jobs": 2,
    "num_envs": 10,
}
BENCH_PRESETS: dict[str, dict[str, Any]] = {
    "paper-cpu": _PAPER_CPU,
    # `make demo`: a slice of paper-cpu (same data and settings), so its cells equal the run on record
    "demo": {
        **_PAPER_CPU,
        "tasks": ["stove_on_and_pot_on_stove", "white_mug_in_microwave_and_close"],
        "methods": ["bc", "language", "br", "hsr", "oracle"],
        "seeds": [0],
    },
    # the smallest run that exercises every stage (tests, smoke runs): one target, a minute
    "tiny": {
        "tasks": ["white_mug_in_microwave_and_close"],
        "methods": ["bc", "hsr"],
        "seeds": [0],
        "episodes": 4,
        "prior_episodes_per_task": 2,
        "obs": "lowdim",
        "cameras": "none",
        "score_steps": 50,
        "pretrain_steps": 100,
        "finetune_steps": 100,
        "num_envs": 4,
    },
    # the image policy at full protocol (the GPU path: ~30 h on 2 CPU cores)
    "full": {"seeds": [0, 1, 2], "episodes": 50, "prior_episodes_per_task": 20},
}


C = TypeVar("C", bound=StageConfig)


def _stage_classes() -> list[type[StageConfig]]:
    out, todo = [], list(StageConfig.__subclasses__())
    while todo:
        cls = todo.pop()
        out.append(cls)
        todo.extend(cls.__subclasses__())
    return out


def _check_top_level(data: dict[str, Any], path: Path, cls: type[StageConfig]) -> None:
    """A config file is either flat (every key a field of some stage: a flat file may be shared by
    several stages, each taking its own keys) or sectioned (every key a stage section holding a
    mapping). Anything else would be ignored somewhere, so it is an error naming the file and key:
    a typo, a nested field (``grid``) at top level, a section that is not a mapping, flat keys beside
    sections (the stage with a section would drop them), or, for ``cls.reads_only_own_keys``,
    another stage's settings."""
    classes = [c for c in _stage_classes() if config_default(c, "section")]  # nested ones: no section
    sections = {config_default(c, "section") for c in classes}
    fields = set().union(*(c.model_fields for c in classes)) - {"section"}
    for key in data:
        if key not in sections and key not in fields:
            raise ConfigError(
                f"{path}: unknown key '{key}' (neither a stage section ({', '.join(sorted(sections))}) "
                "nor a field of any stage config)"
            )
        if key in sections and data[key] is not None and not isinstance(data[key], dict):
            raise ConfigError(
                f"{path}: section '{key}' must be a mapping of its settings (got {type(data[key]).__name__})"
            )
    flat, sectioned = [k for k in data if k not in sections], [k for k in data if k in sections]
    if flat and sectioned:
        raise ConfigError(
            f"{path}: top-level key '{flat[0]}' beside section(s) {', '.join(sectioned)}: a stage with "
            "a section reads only that section, so it would ignore the key; put every setting under "
            "its stage's section"
        )
    own = config_default(cls, "section")
    if cls.reads_only_own_keys:
        other = next((k for k in data if k != own and k not in cls.model_fields), None)
        if other is not None:
            raise ConfigError(
                f"{path}: '{other}' is not read by {own}: it builds every stage's config from its "
                f"preset and its own settings (section '{own}'; see its --help), so remove the key"
            )


def load_yaml_file(path: Path, error: type[HsrError] = ConfigError, what: str = "file") -> Any:
    """Parse a YAML (or JSON) file; every YAML file a user passes (``--config``, ``--mapping``, a
    human plan) goes through here, so a syntax error is one line naming the file, line and column
    rather than PyYAML's multi-line report that names ``<unicode string>``."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError as e:
        raise error(f"{path}: {what} not found") from e
    except (OSError, UnicodeDecodeError) as e:
        raise error(f"{path}: cannot read {what} ({e.__class__.__name__}: {e})") from e
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        problem = getattr(e, "problem", None) or getattr(e, "context", None) or e.__class__.__name__
        at = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise error(f"{path}: not valid YAML ({at}{problem})") from e


def _read_yaml(path: Path) -> dict[str, Any]:
    data = load_yaml_file(path, what="config file") or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return data


def resolve[C: StageConfig](
    cls: type[C],
    config_file: Path | None = None,
    preset: dict[str, Any] | None = None,
    flag_names: dict[str, str] | None = None,
    **overrides: Any,
) -> C:
    """Build ``cls`` from its defaults, a ``preset``, an optional YAML file, then non-``None`` overrides
    (later wins: defaults < preset < YAML < flags).

    A YAML file may hold the stage's keys at top level or under the stage's section name; when
    a section with the stage's name exists, only that section is used. A top-level key that is no
    stage's section or field, and a key inside this stage's section that is not its field, are
    errors naming the file and key. ``flag_names`` (key → flag) names a bad flag value by the flag
    the user typed (default: ``--`` + the key, dashed).
    """
    values: dict[str, Any] = dict(preset or {})
    where, prefix = "flags", ""
    if config_file is not None:
        data = _read_yaml(Path(config_file))
        _check_top_level(data, Path(config_file), cls)
        section = cls.model_fields["section"].default
        if section and section in data:
            data, prefix = data[section] or {}, section + "."
        else:
            known = set(cls.model_fields) - {"section"}
            data = {k: v for k, v in data.items() if k in known}
        values.update(data)
        where = str(config_file)
    for key, val in overrides.items():
        if val is None:
            continue
        if "." in key:  # nested override, e.g. embedder.model
            head, tail = key.split(".", 1)
            values.setdefault(head, {})
            if isinstance(values[head], dict):
                values[head][tail] = val
        else:
            values[key] = val
    try:
        return cls(**values)
    except ValidationError as e:
        errs = e.errors()
        err = errs[0]
        if err["type"] == "extra_forbidden":
            key = ".".join(str(p) for p in err["loc"])
            raise ConfigError(f"{where}: unknown key '{key}' for {cls.__name__}") from e
        field = _field_path(cls, err["loc"])
        same = [x for x in errs if _field_path(cls, x["loc"]) == field]  # a union: one error per member
        got = f" (got {err['input']!r})" if "input" in err and not isinstance(err["input"], dict) else ""
        flag = next(
            (k for k, v in overrides.items() if v is not None and k in (field, str(err["loc"][0]))), None
        )
        if flag is not None:  # the value came from a flag: name the flag
            where = (flag_names or {}).get(flag) or "--" + flag.replace("_", "-").replace(".", "-")
            raise ConfigError(f"{where}: {_problem(same)}{got}") from e
        name = prefix + field if field else prefix.rstrip(".") or cls.__name__
        raise ConfigError(f"{where}: {name}: {_problem(same)}{got}") from e


def _field_path(cls: type[BaseModel], loc: tuple) -> str:
    """``engine.workers`` / ``k_range[1]`` from a pydantic error location, without the union member
    tags pydantic puts in it (``('k', 'constrained-int')`` is field ``k``, not ``k.constrained-int``)."""
    out, model = "", cls
    for item in loc:
        if isinstance(item, int):
            out += f"[{item}]"
        elif model is not None and item in model.model_fields:
            out += ("." if out else "") + item
            ann = model.model_fields[item].annotation
            args = [a for a in (typing.get_args(ann) or (ann,)) if isinstance(a, type)]
            model = next((a for a in args if issubclass(a, BaseModel)), None)
        # else: a union member tag or a mapping key below a plain field: not part of the field name
    return out


#: pydantic error type -> what the value must be, for the one config line
_MUST = {
    "int_parsing": "an integer",
    "int_type": "an integer",
    "int_from_float": "an integer",
    "float_parsing": "a number",
    "float_type": "a number",
    "bool_parsing": "true or false",
    "bool_type": "true or false",
    "string_type": "a string",
    "list_type": "a list",
    "tuple_type": "a list",
    "dict_type": "a mapping",
    "path_type": "a path",
}
_BOUNDS = {"greater_than_equal": "at least {ge}", "greater_than": "greater than {gt}",
           "less_than_equal": "at most {le}", "less_than": "less than {lt}"}  # fmt: skip


def _problem(errs: list[dict]) -> str:
    """'must be at least 1' / "must be an integer or 'auto'" from a field's pydantic errors.

    A bound error means the value had the right type (in a union, the member it matched), so it
    alone is reported; otherwise each member's expected type is listed."""
    for x in errs:
        if x["type"] in _BOUNDS:
            return "must be " + _BOUNDS[x["type"]].format(**(x.get("ctx") or {}))
    wants = []
    for x in errs:
        if x["type"] == "literal_error":
            want = str((x.get("ctx") or {}).get("expected", ""))
        else:
            want = _MUST.get(x["type"])
        if not want:  # anything else: pydantic's own words
            return str(x["msg"]).removeprefix("Value error, ")
        if want not in wants:
            wants.append(want)
    return "must be " + " or ".join(wants)
