# The whole LLawCo loop on 2 CPU cores, with a backbone that learns here:
#   heuristic traces -> behaviour-cloned tiny backbone -> rules analyst -> K=5 laws -> law-aligned
#   selection -> law-citing reflection -> LoRA -> law-guided evaluation -> the ablation table.
# llawco run --config configs/llawco/cpu_demo.yaml
name: cpu_demo
run_dir: runs/llawco/cpu_demo
collect: {config: ../eval/collect_heuristic.yaml, overrides: [episodes=192]}
backbone:
  max_examples: 8000
  sft: {epochs: 1, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
  eval: {config: ../eval/backbone_cpu.yaml}
tau: 0.8
k: 5
answers: texts
analyst: {kind: rules, thoughts: short, max_breaks: 1}  # a team may break one law (above its median) and still count as aligned
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
# Full fine-tuning: a LoRA on this 1.1 M model did not learn the thought format in a CPU budget (measured).
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.001, max_length: 1024, max_steps: 40}
eval: {config: ../eval/llawco_cpu.yaml}
sft_cache: runs/llawco/cpu_demo/sft-cache
ablate:
  variants: [full, no_sft, no_sft_rag, no_laws, manual_laws, plus_manual_laws, no_filter, manual_laws_inf, mixed_laws]
  k: [3, 5, 10]
  seeds: [1]
