# The law-guided planner on the CPU backbone (Alice) with a heuristic Bob, on the episodes the ablations
# share. The thought is written freely, the action after "Action:" is decoded among the menu's options.
name: llawco_cpu
split: test
episodes: 24
batch_size: 24
style: compact
agents:
  - {planner: llawco, backend: tiny, options: {constrained: true, answers: texts}}
  - {planner: heuristic}
backends:
  tiny: {type: hf, model: runs/llawco/cpu_demo/backbone/model, batch_size: 48, allowed_decoding: greedy}
sampling: {temperature: 0.0, top_p: 1.0, max_tokens: 40}
output: runs/eval/llawco_cpu
