import os

import pytest

from hsr_curate.plan.backends import LLMPlanner, LocalChatClient, PlannerError


def test_local_needs_a_model_path(tmp_path):
    with pytest.raises(PlannerError, match="needs --model"):
        LocalChatClient(None)
    with pytest.raises(PlannerError, match="does not exist"):
        LocalChatClient(tmp_path / "missing")


@pytest.mark.skipif(
    not os.environ.get("HSR_LOCAL_LLM"), reason="set HSR_LOCAL_LLM to a local model dir or .gguf"
)
def test_local_model_proposes_plans():
    planner = LLMPlanner(LocalChatClient(os.environ["HSR_LOCAL_LLM"], temperature=0.0), "local")
    prop = planner.propose("turn on the stove and put the pot on it", n=3)
    assert prop.plans and all(p.subtasks for p in prop.plans)  # parsed or fallen back, never a crash


def _tiny_causal_lm(root):
    """A randomly initialised 1-layer GPT-2 with a word-level tokenizer, built offline."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

    vocab = "turn on the stove put pot it and plans subtasks score { } [ ] : ,"
    words = ["<unk>", "<eos>", *vocab.split(" ")]
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="<unk>", eos_token="<eos>")
    cfg = GPT2Config(vocab_size=len(words), n_positions=512, n_embd=16, n_layer=1, n_head=2)
    GPT2LMHeadModel(cfg).save_pretrained(root)
    fast.save_pretrained(root)
    return root


def test_transformers_path_runs_and_never_crashes(tmp_path):
    pytest.importorskip("transformers")
    client = LocalChatClient(_tiny_causal_lm(tmp_path / "tiny"), temperature=0.0, max_new_tokens=8)
    prop = LLMPlanner(client, "local").propose("turn on the stove", n=2)
    # a random model writes no JSON: the planner falls back to the instruction and says why
    assert prop.plans[0].subtasks == ["turn on the stove"] or all(p.subtasks for p in prop.plans)
    assert client.model == "tiny" and prop.prompt_hash
