# TAB grounding service. `docker compose up` runs the CPU path against an external OpenAI-compatible VLM
# (TAB_VLM_BASE_URL); `docker compose --profile gpu up` also starts vLLM serving Qwen3-VL (the paper's model).
# Vision replicas: `docker compose up --scale vision=3` (each reserves one GPU).
name: tab

x-common-env: &common-env
  TAB_DATA_DIR: /data
  TAB_LOG_LEVEL: ${TAB_LOG_LEVEL:-INFO}
  TAB_LOG_JSON: "true"

x-agent-env: &agent-env
  <<: *common-env
  TAB_AGENT_REDIS_URL: redis://redis:6379/0
  TAB_AGENT_VISION_URLS: ${TAB_AGENT_VISION_URLS:-http://vision:8001}
  TAB_AGENT_GEOMETRY_URLS: http://geometry:8002
  TAB_AGENT_VLM_URLS: http://vlm-proxy:8003
  TAB_AGENT_RESOLVE_REPLICAS: "true"

x-agent: &agent
  build:
    context: .
    dockerfile: services/agent/Dockerfile
  image: tab/agent:${TAB_VERSION:-dev}
  volumes:
    - tab-data:/data
  depends_on:
    redis:
      condition: service_healthy
  restart: unless-stopped

services:
  redis:
    image: redis:7.2-alpine
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  agent-api:
    <<: *agent
    command: ["agent-api"]
    environment:
      <<: *agent-env
      TAB_AGENT_HOST: 0.0.0.0
      TAB_AGENT_PORT: "8000"
    ports:
      - "${TAB_AGENT_PUBLISH_PORT:-8000}:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 5

  agent-worker:
    <<: *agent
    command: ["agent-worker"]
    environment:
      <<: *agent-env
      TAB_AGENT_WORKER_CONCURRENCY: ${TAB_AGENT_WORKER_CONCURRENCY:-4}
    stop_grace_period: 45s
    depends_on:
      redis:
        condition: service_healthy
      vision:
        condition: service_started
      geometry:
        condition: service_started
      vlm-proxy:
        condition: service_started

  vision:
    build:
      context: .
      dockerfile: services/vision/Dockerfile
    image: tab/vision:${TAB_VERSION:-dev}
    environment:
      <<: *common-env
      TAB_VISION_HOST: 0.0.0.0
      TAB_VISION_PORT: "8001"
      TAB_VISION_BACKENDS: ${TAB_VISION_BACKENDS:-sam3,sam3_tracker,groundingdino}
      TAB_VISION_DEVICE: ${TAB_VISION_DEVICE:-cuda}
      HF_TOKEN: ${HF_TOKEN:-}
    volumes:
      - tab-data:/data
      - hf-cache:/models
    expose:
      - "8001"
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
    restart: unless-stopped

  geometry:
    build:
      context: .
      dockerfile: services/geometry/Dockerfile
    image: tab/geometry:${TAB_VERSION:-dev}
    environment:
      <<: *common-env
      TAB_GEOMETRY_HOST: 0.0.0.0
      TAB_GEOMETRY_PORT: "8002"
    volumes:
      - tab-data:/data
    expose:
      - "8002"
    restart: unless-stopped

  vlm-proxy:
    build:
      context: .
      dockerfile: services/vlm-proxy/Dockerfile
    image: tab/vlm-proxy:${TAB_VERSION:-dev}
    environment:
      <<: *common-env
      TAB_VLM_HOST: 0.0.0.0
      TAB_VLM_PORT: "8003"
      TAB_VLM_BACKEND: openai
      TAB_VLM_BASE_URL: ${TAB_VLM_BASE_URL:-http://vllm:8000/v1}
      TAB_VLM_MODEL: ${TAB_VLM_MODEL:-Qwen/Qwen3-VL-32B-Instruct}
      TAB_VLM_API_KEY: ${TAB_VLM_API_KEY:-EMPTY}
    volumes:
      - tab-data:/data
    expose:
      - "8003"
    restart: unless-stopped

  vllm:
    profiles: ["gpu"]
    image: vllm/vllm-openai:latest
    command:
      - "--model"
      - "${TAB_VLM_MODEL:-Qwen/Qwen3-VL-32B-Instruct}"
      - "--dtype"
      - "bfloat16"
      - "--max-model-len"
      - "32768"
      - "--limit-mm-per-prompt"
      - '{"image": 24, "video": 0}'
      - "--gpu-memory-utilization"
      - "0.92"
    environment:
      HF_TOKEN: ${HF_TOKEN:-}
    volumes:
      - hf-cache:/root/.cache/huggingface
    ipc: host
    expose:
      - "8000"
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

volumes:
  tab-data:
  redis-data:
  hf-cache:
