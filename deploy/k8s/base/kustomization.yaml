# TAB on Kubernetes: what every cluster runs. Overlays add the vision backend, the VLM server and autoscaling:
#   kubectl apply -k deploy/k8s/overlays/sim   laptop cluster (kind, minikube): simulators, CPU only
#   kubectl apply -k deploy/k8s/overlays/gpu   GPU nodes: real models, KEDA autoscaling on queue depth
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
labels:
  - pairs:
      app.kubernetes.io/part-of: tab
    includeSelectors: false
resources:
  - storage.yaml
  - redis.yaml
  - agent-api.yaml
  - agent-worker.yaml
  - vision.yaml
  - geometry.yaml
  - vlm-proxy.yaml
  - retention.yaml
  - pdb.yaml
configMapGenerator:
  # Environment of every TAB container. No credential here: the service token and the API keys file come from
  # the Secret `tab-secrets` (keys `service_token`, `api_keys.json`), which the operator creates from the files
  # of `make secrets` and every TAB Deployment mounts as files under /run/secrets/tab (docs/security.md).
  - name: tab-env
    literals:
      - TAB_DATA_DIR=/data
      - TAB_LOG_LEVEL=INFO
      - TAB_LOG_JSON=true
      - TAB_AGENT_HOST=0.0.0.0
      - TAB_VISION_HOST=0.0.0.0
      - TAB_GEOMETRY_HOST=0.0.0.0
      - TAB_VLM_HOST=0.0.0.0
      - TAB_AGENT_REDIS_URL=redis://redis:6379/0
      # `vision` is a headless Service: the agent resolves it to every ready vision pod, one replica each.
      - TAB_AGENT_VISION_URLS=http://vision:8001
      - TAB_AGENT_GEOMETRY_URLS=http://geometry:8002
      - TAB_AGENT_VLM_URLS=http://vlm-proxy:8003
      - TAB_AGENT_RESOLVE_REPLICAS=true
      - TAB_AGENT_WORKER_PORT=8004
      # `vlm-server` is the simulated VLM (sim overlay) or vLLM (gpu overlay).
      - TAB_VLM_BACKEND=openai
      - TAB_VLM_BASE_URL=http://vlm-server:8000/v1
      - TAB_VLM_MODEL=Qwen/Qwen3-VL-32B-Instruct-FP8
images:
  - name: tab/agent
    newTag: "0.1.0"
  - name: tab/vision
    newTag: "0.1.0-cpu"
  - name: tab/geometry
    newTag: "0.1.0"
  - name: tab/vlm-proxy
    newTag: "0.1.0"
