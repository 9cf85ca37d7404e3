#!/usr/bin/env bash
# The paper's real-robot recipe on a DROID prior (lerobot's DROID 1.0.1 port layout): pretrain on
# the reranked top ~3 % of prior frames (D_rerank), then finetune on the target demos alone.
#
#   examples/droid_recipe.sh                   # offline: a tiny DROID-port prior/target written by lerobot
#   PRIOR=/data/droid_1.0.1 TARGET=/data/my_5_demos TASK="put the marker in the cup" examples/droid_recipe.sh
#
# Steps: info --mapping droid (what each canonical name resolves to, failures, empty instructions)
# → cluster (every instruction variant is a point; episodes without one are left out and counted)
# → score → plan → retrieve (failed episodes are not candidates; --include-failures keeps them)
# → train --pretrain-on rerank --finetune-on target. The droid preset reads joint positions +
# gripper for state and action (observation.state, action); MAPPING=droid_cartesian reads the
# cartesian split keys instead. The bundled policy stands in for the paper's VLA here; on a GPU,
# POLICY=lerobot:smolvla (or act) trains a lerobot policy through the same stages.
set -euo pipefail
cd "$(dirname "$0")/.."

HSR=${HSR:-.venv/bin/hsr-curate}
WORK=${WORK:-$(mktemp -d -t hsr-droid-XXXX)}
MAPPING=${MAPPING:-droid}
POLICY=${POLICY:-bundled}
K=${K:-6}                          # DROID-sized priors: the paper's 10 (or auto)
SCORE_STEPS=${SCORE_STEPS:-100}    # paper scale: 2000
PRETRAIN_STEPS=${PRETRAIN_STEPS:-200}
FINETUNE_STEPS=${FINETUNE_STEPS:-200}
export HF_HUB_OFFLINE=${HF_HUB_OFFLINE:-1} OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE} SVT_LOG=${SVT_LOG:-1}
echo "working in $WORK"

if [ -z "${PRIOR:-}" ]; then
  PRIOR=$WORK/prior TARGET=$WORK/target
  .venv/bin/python - "$WORK" <<'PY'
import sys
from pathlib import Path
from hsr_curate.data.synthetic import droid_demo_episodes, make_droid_dataset
work = Path(sys.argv[1])
prior, target = droid_demo_episodes()
make_droid_dataset(work / "prior", prior, repo_id="local/droid_prior")
make_droid_dataset(work / "target", target, seed=1, repo_id="local/droid_target")
PY
  TASK=${TASK:-"put the marker in the cup and close the top drawer"}
fi
: "${TARGET:?set TARGET to your target demos}" "${TASK:?set TASK to the target instruction}"

"$HSR" info "$PRIOR" --mapping "$MAPPING"
"$HSR" cluster "$PRIOR" --mapping "$MAPPING" --k "$K" --out "$WORK/skills" --overwrite
"$HSR" score "$PRIOR" --skills "$WORK/skills" --mapping "$MAPPING" --steps "$SCORE_STEPS" --out "$WORK/skills-scored" --overwrite
"$HSR" plan "$TASK" --skills "$WORK/skills-scored" --out "$WORK/PLAN.json" --overwrite
"$HSR" retrieve --prior "$PRIOR" --target "$TARGET" --plan "$WORK/PLAN.json" --mapping "$MAPPING" \
  --out "$WORK/retrieved" --overwrite
"$HSR" train --target "$TARGET" --retrieved "$WORK/retrieved" --policy "$POLICY" \
  --pretrain-on rerank --finetune-on target \
  --pretrain-steps "$PRETRAIN_STEPS" --finetune-steps "$FINETUNE_STEPS" --out "$WORK/policy" --overwrite
echo "policy: $WORK/policy (stage 1 on $WORK/retrieved/d_rerank, stage 2 on $TARGET)"
