# agent-api and agent-worker (same image, different command). No torch: the agent never runs a model.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 TAB_DATA_DIR=/data
WORKDIR /app
COPY shared/schemas /app/shared/schemas
COPY shared/common /app/shared/common
COPY shared/scenes /app/shared/scenes
COPY services/agent /app/services/agent
RUN pip install /app/shared/schemas /app/shared/common /app/shared/scenes /app/services/agent
USER 1000:1000
EXPOSE 8000
CMD ["agent-api"]
