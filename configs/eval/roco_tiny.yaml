# roco planner for both agents on the tiny local model (build it first: agents tiny-model --out runs/tiny-model).
name: roco_tiny
split: tdw24-test
batch_size: 24
style: compact
agents:
  - {planner: roco, backend: tiny}
  - {planner: roco, backend: tiny}
backends:
  tiny: {type: hf, model: runs/tiny-model, batch_size: 48}
sampling: {temperature: 0.7, top_p: 1.0, max_tokens: 64}
output: runs/eval/roco_tiny
