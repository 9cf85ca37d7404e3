"""The paper's baselines, each a :class:`~hsr_curate.retrieve.base.RetrievalMethod`."""
