# vlm-proxy: talks to an OpenAI-compatible server by default. Build with --build-arg EXTRAS=transformers
# to run Qwen-VL in process on a single-GPU host.
FROM python:3.11-slim
ARG EXTRAS=""
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 TAB_DATA_DIR=/data
WORKDIR /app
COPY shared/schemas /app/shared/schemas
COPY shared/common /app/shared/common
COPY services/vlm-proxy /app/services/vlm-proxy
RUN pip install /app/shared/schemas /app/shared/common "/app/services/vlm-proxy${EXTRAS:+[$EXTRAS]}"
USER 1000:1000
EXPOSE 8003
CMD ["tab-vlm-proxy"]
