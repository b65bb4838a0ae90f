# The CPU backbone (behaviour cloning, llawco.backbone) playing Alice with a heuristic Bob: its own
# transport rate. `llawco run` points the hf backend at the backbone it built.
name: backbone_cpu
split: test
episodes: 48
batch_size: 48
style: compact
agents:
  - {planner: react, backend: tiny, options: {constrained: true, answers: texts}}
  - {planner: heuristic}
backends:
  tiny: {type: hf, model: runs/llawco/cpu_demo/backbone/model, batch_size: 48, allowed_decoding: greedy}
sampling: {temperature: 0.0, top_p: 1.0, max_tokens: 32}
output: runs/eval/backbone_cpu
