# vision: SAM3 / SAM / GroundingDINO through transformers on a CUDA host (torch's PyPI wheels bundle CUDA).
# Scale with `docker compose up --scale vision=N`; replicas are stateless and share the data volume's cache.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 TAB_DATA_DIR=/data HF_HOME=/models
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY shared/schemas /app/shared/schemas
COPY shared/common /app/shared/common
COPY shared/scenes /app/shared/scenes
COPY services/vision /app/services/vision
RUN pip install /app/shared/schemas /app/shared/common /app/shared/scenes /app/services/vision
USER 1000:1000
EXPOSE 8001
CMD ["tab-vision"]
