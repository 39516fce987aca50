# geometry: CPU only. open3d-cpu links libGL/libEGL/libX11 and libusb even headless.
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 TAB_DATA_DIR=/data
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libegl1 libx11-6 libgomp1 libusb-1.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY shared/schemas /app/shared/schemas
COPY shared/common /app/shared/common
COPY shared/scenes /app/shared/scenes
COPY services/geometry /app/services/geometry
RUN pip install /app/shared/schemas /app/shared/common /app/shared/scenes /app/services/geometry
USER 1000:1000
EXPOSE 8002
CMD ["tab-geometry"]
