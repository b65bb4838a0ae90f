# The law study's smoke run (under 15 minutes on 2 CPU cores): the same chain and settings as
# cpu_study.yaml on fewer episodes, a smaller backbone and SFT budget and four rows. `.ci/run` reruns it and
# compares its table exactly with the committed docs/cpu_study/quick/ablations*.md, one per kind of CPU
# (training is deterministic on one kind of CPU; another trains another model, docs/cpu_study/README.md),
# so that a committed result cannot go stale silently.
#   llawco ablate --config configs/llawco/cpu_study_quick.yaml
name: cpu_study_quick
run_dir: runs/llawco/cpu_study_quick
collect: {config: ../eval/collect_study.yaml, overrides: [episodes=128, batch_size=128]}
backbone:
  agents: [0]
  max_examples: 4000
  law_share: 0.5
  sft: {epochs: 1, batch_size: 4, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 12, max_length: 768, max_steps: 120, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [episodes=32, batch_size=32]}
sft_cache: runs/llawco/cpu_study_quick/sft-cache
ablate:
  variants: [population, base, full, no_filter]
  k: []
  seeds: []
  study_queries: 20
