# One image for every service; the compose file picks the command. Built from the repository root:
#   docker compose -f deploy/docker-compose.yml build
FROM python:3.11-slim
WORKDIR /app
ENV PYTHONUNBUFFERED=1
# torch first, from the CPU wheel index: an open range on PyPI pulls a multi-GB CUDA build.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
COPY pyproject.toml README.md ./
COPY schemas schemas
COPY services services
COPY deploy deploy
RUN pip install --no-cache-dir .
ENTRYPOINT ["uavugv"]
