# Choosing the SFT recipe on train episodes (never the test ones): the study's traces and backbone
# (run the study's chain first), evaluated on 96 train episodes from 100000 (the ceiling's tuning
# episodes). The recipes tried are in docs/cpu_study/tuning/:
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.learning_rate=1e-3 sft.max_steps=40 sft.warmup_steps=4
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.learning_rate=3e-4 sft.max_steps=120 sft.warmup_steps=12
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.lora=true sft.rank=16 sft.alpha=32 \
#       sft.learning_rate=2e-3 sft.max_steps=120 sft.warmup_steps=12
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml    (the recipe the study uses: lr 1e-4, 240 steps)
# Tried after the study (docs/cpu_study/README.md, "the SFT recipe is on a plateau"), with 'ablate.variants=[base,full]'
# 'ablate.seeds=[]' (the first three also with sft.seed=1):
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.max_steps=360 sft.warmup_steps=36
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.learning_rate=2e-4
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.prompt_loss_weight=0.5
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml sft.replay=625   (the backbone's rows mixed in)
# Menu dropout in the backbone (sixteenth session; D the seed, S the share, R=runs/llawco/tune_NAME), after
# `llawco collect --config configs/llawco/cpu_study.yaml`:
#   llawco backbone --config configs/llawco/cpu_study_tune.yaml backbone.dir=R/backbone backbone.seed=D \
#       backbone.menu_dropout=S run_dir=R
#   llawco ablate --config configs/llawco/cpu_study_tune.yaml backbone.dir=R/backbone backbone.seed=D \
#       backbone.menu_dropout=S run_dir=R sft_cache=R/sft-cache 'ablate.seeds=[]'
name: cpu_study_tune
run_dir: runs/llawco/cpu_study_tune
traces: runs/llawco/cpu_study/traces
collect: {config: ../eval/collect_study.yaml}
backbone:
  agents: [0]
  max_examples: 8000
  law_share: 0.5
  dir: runs/llawco/cpu_study/backbone  # the study's own backbone
  sft: {epochs: 2, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 24, max_length: 768, max_steps: 240, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [split=train, start=100000, episodes=96, batch_size=96]}
sft_cache: runs/llawco/cpu_study_tune/sft-cache
ablate:
  variants: [base, full, no_filter]
  k: []
  seeds: [1]
  study_queries: 0
