# vlm-proxy: talks to an OpenAI-compatible server by default (vLLM, or the simulated VLM in the sim profile).
# Build from the repository root. --build-arg EXTRAS=transformers runs Qwen-VL in process on a GPU host.
FROM python:3.11.7-slim-bookworm
ARG EXTRAS=""
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 TAB_DATA_DIR=/data HF_HOME=/models
RUN apt-get update && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
RUN groupadd --gid 10001 tab && useradd --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin tab \
    && install -d -o tab -g tab -m 2770 /data /models
WORKDIR /app
COPY requirements/lock.txt requirements/lock.txt
COPY shared/schemas shared/schemas
COPY shared/common shared/common
COPY shared/scenes shared/scenes
COPY services/vlm-proxy services/vlm-proxy
RUN pip install -c requirements/lock.txt ./shared/schemas ./shared/common ./shared/scenes "./services/vlm-proxy${EXTRAS:+[$EXTRAS]}"
USER tab:tab
VOLUME ["/data", "/models"]
EXPOSE 8003
CMD ["tab-vlm-proxy"]
