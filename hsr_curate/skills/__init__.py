"""Skills: discover them from a prior's instructions (``cluster``) and map any text to one.

``SkillSet`` is what later stages use; the pure cores live in :mod:`.parse` (instruction → action
text), :mod:`.features` (skill / plain featurisation) and :mod:`.cluster` (K-means, names, table).
"""

from hsr_curate.skills.features import FeatureSpec, featurize
from hsr_curate.skills.skillset import SkillSet, update_confidence

__all__ = ["FeatureSpec", "SkillSet", "featurize", "update_confidence"]
