# antijam in a container: the CPU build of torch, the package, its scenarios.
#   docker build -f deploy/container/Dockerfile -t antijam .
#   docker compose -f deploy/container/compose.yaml up
FROM python:3.11-slim

WORKDIR /opt/antijam
# CPU torch first, from PyTorch's CPU wheel index: the default one pulls several GB of CUDA.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu "torch>=2.3,<2.14"
COPY pyproject.toml README.md ./
COPY models models
COPY gcs gcs
COPY sitl_stub sitl_stub
COPY scenarios scenarios
RUN pip install --no-cache-dir . \
    && useradd --system --home /var/lib/antijam --create-home antijam
USER antijam
ENTRYPOINT ["antijam"]
CMD ["--help"]
