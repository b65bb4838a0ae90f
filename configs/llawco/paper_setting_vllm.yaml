# The paper's setting with a real backbone: the planner's own model collects traces, analyses failures,
# writes laws and thoughts; LoRA on a local copy of the same model; evaluation served by vLLM, which loads
# each tuned adapter at run time (register_adapters) under the name llawco-<key>:
#   VLLM_ALLOW_RUNTIME_LORA_UPDATING=True vllm serve Qwen/Qwen3-14B --enable-lora --max-lora-rank 16 --port 8000
# Variants without SFT ask the base model (backends.vllm.model) itself.
name: paper_setting
run_dir: runs/llawco/paper
collect: {config: ../eval/react_vllm.yaml, overrides: [split=train, episodes=500]}
tau: 1.0
k: 5
analyst:
  kind: llm
  backend: {type: openai, model: Qwen/Qwen3-14B, base_urls: [http://127.0.0.1:8000/v1], cache: runs/cache/analyst.sqlite}
# LoRA preset for 8-14B models (llawco/sft.py PRESETS: rank 16, bf16, checkpointing); effective batch 4.
sft: {preset: large, model: /models/Qwen3-14B, epochs: 2, batch_size: 2, gradient_accumulation_steps: 2}
sft_cache: runs/llawco/paper/sft-cache
register_adapters: true
eval: {config: ../eval/coela_vllm.yaml, overrides: [agents.0.planner=llawco, agents.1.planner=llawco]}
# The paper's ablations (they follow `llawco run`; or `llawco ablate --config ...`): every variant on the
# same test episodes.
manual_laws: ../laws/manual.yaml
ablate:
  variants: [full, no_sft, no_sft_rag, no_laws, manual_laws, plus_manual_laws, no_filter, manual_laws_inf, mixed_laws]
  k: [3, 5, 10]
  seeds: [1, 2, 3]
  study_queries: 100
