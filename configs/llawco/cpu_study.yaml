# The law study on 2 CPU cores: population traces (Alice drawn from the behaviour population, small trips
# in its majority, Bob a random partner) -> one backbone, cloned from the whole population on ReAct and
# law-format prompts and shared by every row -> rules analyst on Alice's own patterns -> K state laws
# (one law per state where the action turns on it) ranked by lift -> law-aligned selection ->
# `<law> | <state fact>` thoughts -> the same SFT budget for every variant -> law-guided play beside the
# same partner on 160 test episodes fixed before any training, the thought chosen among the laws of the
# prompt with the fact the observation shows (`thought_decoding: observed`).
#   llawco ceiling --config configs/llawco/cpu_study.yaml --split train --start 100000   (tuned here)
#   llawco ceiling --config configs/llawco/cpu_study.yaml                                (the test ceiling)
#   llawco ablate --config configs/llawco/cpu_study.yaml
# tau, rank and K were chosen on the ceiling of 512 train episodes from 100000, the SFT recipe on 96 of
# them (cpu_study_tune.yaml); the collection, the backbone's and analyst's options and the observed thought
# on the 96 tuning episodes on two backbone draws (cpu_study_small_trips_explore_status_tune.yaml, the
# eighteenth to twenty-third sessions); docs/cpu_study/README.md says how.
name: cpu_study
run_dir: runs/llawco/cpu_study
collect:
  config: ../eval/collect_study.yaml
  overrides: [explore_status=true, episodes=1536, agents.0.options.prevalence.small_trips=0.6]
backbone:
  agents: [0]
  max_examples: 8000
  law_share: 0.5
  room_fact: status
  law_choice: drawn
  state_laws: true
  sft: {epochs: 2, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0, full_load: 2, room_fact: status, state_laws: true}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 24, max_length: 768, max_steps: 240, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [explore_status=true, agents.0.options.thought_decoding=observed]}
sft_cache: runs/llawco/cpu_study/sft-cache
ablate:
  variants: [population, base, no_sft, full, no_laws, no_filter, no_thought, manual_laws, mixed_laws]
  k: [1, 2, 3, 5]
  seeds: [1, 2]
  planners: [react, roco, coela, commpartnr]  # the second table: the planners on the same backbone
  study_queries: 100
