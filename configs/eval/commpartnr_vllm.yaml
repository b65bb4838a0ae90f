# commpartnr planner for both agents on a vLLM (or any OpenAI-compatible) endpoint, e.g.
#   vllm serve Qwen/Qwen3-14B --port 8000
name: commpartnr_vllm
split: tdw24-test
batch_size: 24
style: full
agents:
  - {planner: commpartnr, backend: vllm}
  - {planner: commpartnr, backend: vllm}
backends:
  vllm:
    type: openai
    model: Qwen/Qwen3-14B
    base_urls: [http://127.0.0.1:8000/v1]
    concurrency: 64
    timeout: 120
    cache: runs/cache/commpartnr_vllm.sqlite
sampling: {temperature: 0.7, top_p: 1.0, max_tokens: 64}
output: runs/eval/commpartnr_vllm
