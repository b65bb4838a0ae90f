# The whole chain on a CPU: heuristic traces -> rules analyst -> K=5 laws -> law-aligned selection ->
# law-citing reflection -> LoRA on the tiny model -> law-guided evaluation.
# Build the model first: agents tiny-model --out runs/tiny-model
name: heuristic_rules_tiny
run_dir: runs/llawco/heuristic_rules_tiny
collect: {config: ../eval/collect_heuristic.yaml, overrides: [episodes=64]}
tau: 0.8
k: 5
analyst: {kind: rules, max_breaks: 1}  # one law broken (above its median) is tolerated
reflect_agents: [0]
# The tiny model is untrained: its final norm trains beside the LoRA (a LoRA alone stalls on tied, frozen
# embeddings) and goes into sft/base, which the LoRA-only adapter is served on.
sft: {model: runs/tiny-model, lora: true, rank: 8, alpha: 16, modules_to_save: [norm], epochs: 1, batch_size: 8, max_length: 1024}
eval: {config: ../eval/llawco_tiny.yaml}
