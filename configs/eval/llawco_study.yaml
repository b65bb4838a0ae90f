# The law study's evaluation: the law-guided planner on the CPU backbone (Alice) beside the collection's
# partner (Bob), on 160 test episodes fixed before any training. The thought is written freely (at most
# 24 tokens: `<law> | <state fact>`), the action after "Action:" is decoded among the menu's options.
name: llawco_study
split: test
episodes: 160
batch_size: 80
style: compact
agents:
  - planner: llawco
    backend: tiny
    options:
      constrained: true
      answers: texts
      # the population's own messages, offered as answers: the law planner can talk
      messages: ["Let us divide the rooms: I explore mine, you explore yours.", "I am still working on it."]
  - {planner: random}
backends:
  tiny: {type: hf, model: runs/llawco/cpu_study/backbone/model, batch_size: 80, allowed_decoding: greedy}
sampling: {temperature: 0.0, top_p: 1.0, max_tokens: 24}
trace_prompts: true
output: runs/eval/llawco_study
