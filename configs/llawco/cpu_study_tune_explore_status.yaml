# The study's tuning setting (cpu_study_tune.yaml) with `explore_status: true` in every menu: the explore
# option names the room's status ("explore current room <Kitchen> (5000), fully explored"), in the
# collected traces, so in the backbone's and SFT's rows, and in the evaluation. Its own collection and
# backbone (the prompts differ from the study's). The tuning episodes only, never the test ones:
#   llawco collect --config configs/llawco/cpu_study_tune_explore_status.yaml
#   llawco backbone --config configs/llawco/cpu_study_tune_explore_status.yaml      (about 30 min here)
#   llawco ablate --config configs/llawco/cpu_study_tune_explore_status.yaml
# A second draw: backbone.seed=1 backbone.dir=R/backbone1 run_dir=R/seed1 sft_cache=R/seed1/sft-cache,
# with R=runs/llawco/cpu_study_tune_explore_status and traces=R/traces.
# The rows of docs/cpu_study (seventeenth session): "ablate.variants=[base,full,no_filter,no_thought,no_laws]"
# (and no_sft); Full's thought forms: analyst.room_fact=here, analyst.thoughts=fact_first, each in its own run_dir.
name: cpu_study_tune_explore_status
run_dir: runs/llawco/cpu_study_tune_explore_status
collect: {config: ../eval/collect_study.yaml, overrides: [explore_status=true]}
backbone:
  agents: [0]
  max_examples: 8000
  law_share: 0.5
  sft: {epochs: 2, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 24, max_length: 768, max_steps: 240, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [split=train, start=100000, episodes=96, batch_size=96, explore_status=true]}
sft_cache: runs/llawco/cpu_study_tune_explore_status/sft-cache
ablate:
  variants: [base, full, no_filter]
  k: []
  seeds: []
  study_queries: 0
