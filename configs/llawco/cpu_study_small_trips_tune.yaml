# A probe of the law study, on the 96 tuning episodes (train, from 100000) only: one habit in the
# majority (small_trips at 0.6, the others 0.25), 1,536 collected episodes (100 aligned), the room here in
# Full's thoughts, its own two-epoch backbone (docs/cpu_study/README.md, fourteenth session):
#   llawco ceiling --config configs/llawco/cpu_study_small_trips_tune.yaml --split train --start 100000 \
#       --episodes 512 'ablate.variants=[population,base,full,no_filter,no_laws]' 'ablate.k=[1,2,3,5]'
#   llawco ablate --config configs/llawco/cpu_study_small_trips_tune.yaml
# (the name and paths are those it ran under, so that the committed tables' config hash is this file's).
name: p6
run_dir: runs/llawco/p6
collect:
  config: ../eval/collect_study.yaml
  overrides: [episodes=1536, agents.0.options.prevalence.small_trips=0.6, output=runs/eval/collect_p6]
backbone:
  agents: [0]
  max_examples: 8000
  law_share: 0.5
  sft: {epochs: 2, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0, room_fact: here}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 24, max_length: 768, max_steps: 240, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [split=train, start=100000, episodes=96, batch_size=96, backends.tiny.model=runs/llawco/p6/backbone/model]}
sft_cache: runs/llawco/p6/sft-cache
ablate:
  variants: [base, full, no_filter]
  k: []
  seeds: []
  study_queries: 0
