# TAB grounding service. Pick a profile (see docs/deployment.md):
#   docker compose --profile sim up    whole system on a laptop: oracle vision + simulated VLM, CPU only, no GPU
#   docker compose --profile gpu up    real models: vision on GPU ${TAB_VISION_GPU:-0}, vLLM (Qwen3-VL FP8) on GPU
#                                      ${TAB_VLLM_GPU:-1}; each GPU service gets its own device
# More vision replicas, one per GPU: python deploy/compose/vision_replicas.py --gpus 2,3,4 > vision-replicas.yml
#   docker compose -f docker-compose.yml -f vision-replicas.yml --profile gpu up
# (`--scale vision=N` would put every replica on the same device.) Images are built from this checkout; the
# services share the data volume through group 10001 (docs/deployment.md, "Shared data root").
# Secure mode always: create the secrets first (`make secrets`: ./secrets/service_token and api_keys.json, and a
# first API key printed once); `up` refuses to start without them (docs/security.md, "Compose").
name: tab

x-common-env: &common-env
  TAB_DATA_DIR: /data
  TAB_LOG_LEVEL: ${TAB_LOG_LEVEL:-INFO}
  TAB_LOG_JSON: "true"

# Every TAB service (agent API and worker, vision, geometry, vlm-proxy) requires and sends the service token,
# read from the mounted secret file; it is re-read when the file changes (rotation without a restart).
x-tab-env: &tab-env
  <<: *common-env
  TAB_SERVICE_TOKEN_FILE: /run/secrets/service_token

x-token-secret: &token-secret
  source: service_token
  target: /run/secrets/service_token

x-agent-env: &agent-env
  <<: *tab-env
  TAB_AGENT_HOST: 0.0.0.0
  TAB_AGENT_REDIS_URL: redis://redis:6379/0
  # "vision" is the service (gpu profile) or the network alias of vision-sim (sim profile); with
  # RESOLVE_REPLICAS the agent expands it into every replica's address.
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
  restart: unless-stopped

x-vision-env: &vision-env
  <<: *tab-env
  TAB_VISION_HOST: 0.0.0.0
  TAB_VISION_PORT: "8001"

x-vision-healthcheck: &vision-healthcheck
  # /readyz answers 200 once every configured backend is loaded and warmed up.
  test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8001/readyz', timeout=3)"]
  interval: 10s
  timeout: 5s
  retries: 3
  start_period: 900s

services:
  redis:
    image: redis:7.2.5-alpine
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
      TAB_AGENT_PORT: "8000"
      TAB_AGENT_API_KEYS_FILE: /run/secrets/api_keys.json
    secrets:
      - *token-secret
      - source: api_keys
        target: /run/secrets/api_keys.json
    ports:
      - "${TAB_AGENT_PUBLISH_PORT:-8000}:8000"
    depends_on:
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s

  agent-worker:
    <<: *agent
    command: ["agent-worker"]
    environment:
      <<: *agent-env
      TAB_AGENT_WORKER_PORT: "8004"
      TAB_AGENT_WORKER_CONCURRENCY: ${TAB_AGENT_WORKER_CONCURRENCY:-4}
    secrets:
      - *token-secret
    expose:
      - "8004"
    stop_grace_period: 45s
    # Jobs start only once every tool service is ready (models warm); the vision service of the profile not
    # chosen is not required.
    depends_on:
      redis:
        condition: service_healthy
      geometry:
        condition: service_healthy
      vlm-proxy:
        condition: service_healthy
      vision:
        condition: service_healthy
        required: false
      vision-sim:
        condition: service_healthy
        required: false
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8004/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s

  geometry:
    build:
      context: .
      dockerfile: services/geometry/Dockerfile
    image: tab/geometry:${TAB_VERSION:-dev}
    environment:
      <<: *tab-env
      TAB_GEOMETRY_HOST: 0.0.0.0
      TAB_GEOMETRY_PORT: "8002"
    secrets:
      - *token-secret
    volumes:
      - tab-data:/data
    expose:
      - "8002"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8002/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s
    restart: unless-stopped

  vlm-proxy:
    build:
      context: .
      dockerfile: services/vlm-proxy/Dockerfile
    image: tab/vlm-proxy:${TAB_VERSION:-dev}
    environment:
      <<: *tab-env
      TAB_VLM_HOST: 0.0.0.0
      TAB_VLM_PORT: "8003"
      TAB_VLM_BACKEND: openai
      # "vlm-server" is the alias of vllm (gpu profile) and of simvlm (sim profile); set TAB_VLM_BASE_URL for an
      # external OpenAI-compatible server instead.
      TAB_VLM_BASE_URL: ${TAB_VLM_BASE_URL:-http://vlm-server:8000/v1}
      TAB_VLM_MODEL: ${TAB_VLM_MODEL:-Qwen/Qwen3-VL-32B-Instruct-FP8}
      TAB_VLM_API_KEY: ${TAB_VLM_API_KEY:-EMPTY}
    secrets:
      - *token-secret
    volumes:
      - tab-data:/data
    expose:
      - "8003"
    depends_on:
      vllm:
        condition: service_healthy
        required: false
      simvlm:
        condition: service_healthy
        required: false
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8003/readyz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s
    restart: unless-stopped

  # --- sim profile: simulators instead of models (test doubles; they answer from generated scenes' ground truth)
  vision-sim:
    profiles: ["sim"]
    build:
      context: .
      dockerfile: services/vision/Dockerfile
    image: tab/vision:${TAB_VERSION:-dev}-cpu
    environment:
      <<: *vision-env
      TAB_VISION_BACKENDS: oracle
      TAB_VISION_DEVICE: cpu
    secrets:
      - *token-secret
    volumes:
      - tab-data:/data
    expose:
      - "8001"
    networks:
      default:
        aliases: [vision]
    healthcheck: *vision-healthcheck
    restart: unless-stopped

  simvlm:
    profiles: ["sim"]
    build:
      context: .
      dockerfile: sim/Dockerfile
    image: tab/sim:${TAB_VERSION:-dev}
    command: ["python", "-m", "tab_sim.vlm", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *common-env
    volumes:
      - tab-data:/data
    expose:
      - "8000"
    networks:
      default:
        aliases: [vlm-server]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/v1/models', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  # One-shot: a synthetic room under /data/scenes to try the system with (register it, then query it).
  sim-scenes:
    profiles: ["sim"]
    build:
      context: .
      dockerfile: sim/Dockerfile
    image: tab/sim:${TAB_VERSION:-dev}
    command: ["python", "-m", "tab_sim", "generate", "--rooms", "1", "--frames", "120", "--out", "/data/scenes"]
    environment:
      <<: *common-env
    volumes:
      - tab-data:/data
    depends_on:
      simvlm:
        condition: service_started
    restart: "no"

  # --- gpu profile: the paper's models, each GPU service on its own device
  vision:
    profiles: ["gpu"]
    build:
      context: .
      dockerfile: services/vision/Dockerfile
      args:
        TORCH_INDEX: https://pypi.org/simple
    image: tab/vision:${TAB_VERSION:-dev}-cuda
    environment:
      <<: *vision-env
      TAB_VISION_BACKENDS: ${TAB_VISION_BACKENDS:-sam3,sam3_tracker,groundingdino}
      TAB_VISION_DEVICE: cuda
      HF_TOKEN: ${HF_TOKEN:-}
    secrets:
      - *token-secret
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
              device_ids: ["${TAB_VISION_GPU:-0}"]
              capabilities: [gpu]
    healthcheck: *vision-healthcheck
    restart: unless-stopped

  vllm:
    profiles: ["gpu"]
    # Pinned: Qwen3-VL needs vLLM >= 0.11. FP8 weights (about 35 GB) leave room for the KV cache on one 80 GB
    # GPU; for bf16 use two GPUs with tensor parallelism (docs/deployment.md).
    image: vllm/vllm-openai:v0.11.0
    command:
      - "--model"
      - "${TAB_VLM_MODEL:-Qwen/Qwen3-VL-32B-Instruct-FP8}"
      - "--tensor-parallel-size"
      - "1"
      - "--max-model-len"
      - "32768"
      - "--limit-mm-per-prompt"
      - '{"image": 24, "video": 0}'
      - "--gpu-memory-utilization"
      - "0.90"
      - "--port"
      - "8000"
    environment:
      HF_TOKEN: ${HF_TOKEN:-}
    volumes:
      - hf-cache:/root/.cache/huggingface
    ipc: host
    expose:
      - "8000"
    networks:
      default:
        aliases: [vlm-server]
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["${TAB_VLLM_GPU:-1}"]
              capabilities: [gpu]
    healthcheck:
      test: ["CMD", "python3", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=3)"]
      interval: 15s
      timeout: 5s
      retries: 5
      start_period: 1200s
    restart: unless-stopped

volumes:
  tab-data:
  redis-data:
  hf-cache:

# Files on the host, bind-mounted read-only under /run/secrets/ (never baked into an image or an environment
# variable). `make secrets` creates them; TAB_SECRETS_DIR points elsewhere (a tmpfs, a secret manager's mount).
# Rotate by rewriting a file in place (`python deploy/credentials.py ...`): a bind mount follows the file's inode,
# so a file replaced by rename would not be seen by running containers.
secrets:
  service_token:
    file: ${TAB_SECRETS_DIR:-./secrets}/service_token
  api_keys:
    file: ${TAB_SECRETS_DIR:-./secrets}/api_keys.json
