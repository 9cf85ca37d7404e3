"""Policy training (§IV-C): the bundled BC policy, the lerobot adapter, the two-stage/cotrain/bc modes.

Entry points: :func:`hsr_curate.train.two_stage.train` (what ``hsr-curate train`` and the bench call)
and the checkpoint loaders ``policy.load_checkpoint`` / ``lerobot_adapter.load_checkpoint``.
"""
