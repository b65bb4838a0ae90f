# The law study's collection: Alice drawn from the behaviour population, Bob a fixed random partner (the same
# partner as in the study's evaluation, configs/eval/llawco_study.yaml). Observations are traced so that
# the backbone and the SFT data can be built from them; each episode's drawn habits are in its trace.
name: collect_study
split: train
episodes: 384
batch_size: 128
style: compact
agents:
  - planner: population
    options: {seed: 0, prevalence: {no_containers: 0.25, re_explore: 0.25, chatter: 0.25, wander: 0.25,
                                    return_late: 0.25, small_trips: 0.25, epsilon: 0.25, divide_rooms: 0.25}}
  - planner: random  # a weak partner: Alice's habits then decide the outcome (heuristic Bob: range 0.11)
trace_jax_prompts: true
output: runs/eval/collect_study
