# The two tuning settings that each fixed one thing, together, on the 96 tuning episodes (train, from
# 100000) only: the explore option's status in every menu (cpu_study_tune_explore_status.yaml: the backbone
# stops looping) and one habit in the majority with enough data (cpu_study_small_trips_tune.yaml:
# small_trips at 0.6, the others 0.25, 1,536 collected episodes, so that the filter keeps episodes that
# differ from the rest), and small trips counted as Carry Full Loads says (`full_load: 2`: full hands are a
# full load; under the study's 4 a busy two-handed team out-counts the habit, and the law never ranks).
# The study's thoughts (`<law> | <state fact>`, the room fact the study's).
#   llawco collect --config configs/llawco/cpu_study_small_trips_explore_status_tune.yaml
#   llawco backbone --config configs/llawco/cpu_study_small_trips_explore_status_tune.yaml  (about 30 min here)
#   llawco ablate --config configs/llawco/cpu_study_small_trips_explore_status_tune.yaml
# A second draw: backbone.seed=1 backbone.dir=R/backbone1 run_dir=R/seed1 sft_cache=R/seed1/sft-cache,
# with R=runs/llawco/cpu_study_small_trips_explore_status_tune and traces=R/traces. The eighteenth session's
# rows and ceiling: docs/cpu_study/tuning/small_trips06_explore_status_full_load2_*, the ceiling made with
#   llawco ceiling --config FILE --split train --start 100000 --episodes 512 \
#       'ablate.variants=[population,base,full,no_filter,no_laws]' 'ablate.k=[1,2,3,5]'
# The nineteenth session's rows (seed 0): backbone.room_fact=here analyst.room_fact=here, and
# backbone.room_fact=status analyst.room_fact=status backbone.law_choice=drawn (each with its own run_dir,
# backbone.dir and sft_cache): docs/cpu_study/tuning/small_trips06_explore_status_full_load2_backbone_*.
# The twentieth session's (seed 0), each with the status + drawn options above: backbone.thoughts=law
# analyst.thoughts=law (the law alone in the thought), and backbone.model.layers=8 (about 55 min here):
# docs/cpu_study/tuning/small_trips06_explore_status_full_load2_backbone_status_drawn_{law_thoughts,8layers}_*.
# The twenty-first session's, with the same options: backbone.model.layers=8 backbone.seed=1 (the second
# draw), and backbone.sft.max_length=1024 sft.max_length=1024 (whole law prompts in training, seed 0):
# docs/cpu_study/tuning/small_trips06_explore_status_full_load2_backbone_status_drawn_{8layers_seed1,maxlen1024}_*.
# The twenty-second session's, with the same options on both draws (AVX-512 CPU):
# "ablate.variants=[base,full,no_thought,no_thought_loss]" (the thought out of the SFT loss), and Full alone
# in its own run_dir (the same sft_cache) with
# "eval.overrides=[split=train,start=100000,episodes=96,batch_size=96,explore_status=true,agents.0.options.thought_decoding=observed]":
# docs/cpu_study/tuning/small_trips06_explore_status_full_load2_backbone_status_drawn_{thought_loss,observed}_avx512_*.
# The twenty-third session's, with the same options and backbone.state_laws=true analyst.state_laws=true
# (one law per state) on both draws: "ablate.variants=[base,full,no_thought,no_filter]", and Full observed
# as above: docs/cpu_study/tuning/small_trips06_explore_status_full_load2_backbone_status_drawn_state_laws_*.
name: cpu_study_small_trips_explore_status_tune
run_dir: runs/llawco/cpu_study_small_trips_explore_status_tune
collect:
  config: ../eval/collect_study.yaml
  overrides: [explore_status=true, episodes=1536, agents.0.options.prevalence.small_trips=0.6]
backbone:
  agents: [0]
  max_examples: 8000
  law_share: 0.5
  sft: {epochs: 2, batch_size: 16, learning_rate: 0.002, max_length: 768, prompt_loss_weight: 0.5}
tau: 0.6
k: 5
answers: texts
analyst: {kind: rules, rank: lift, thoughts: short, max_breaks: 0, full_load: 2}
reflect_agents: [0]
manual_laws: ../laws/manual.yaml
sft: {lora: false, epochs: 1, batch_size: 8, learning_rate: 0.0001, warmup_steps: 24, max_length: 768, max_steps: 240, seed: 0}
eval: {config: ../eval/llawco_study.yaml, overrides: [split=train, start=100000, episodes=96, batch_size=96, explore_status=true]}
sft_cache: runs/llawco/cpu_study_small_trips_explore_status_tune/sft-cache
ablate:
  variants: [base, full, no_filter, no_thought, no_laws]
  k: []
  seeds: []
  study_queries: 0
