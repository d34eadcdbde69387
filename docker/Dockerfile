# CPU image: the same install steps as the Makefile (apt packages, torch==2.13.0 first, then the project).
FROM python:3.11-slim-bookworm

RUN apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
        libusb-1.0-0 libgl1 libgomp1 make \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/recon-grasp
# torch first and pinned: a bare requirement would pull a multi-GB CUDA build.
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md cli.py ./
COPY recongen recongen
COPY recontrain recontrain
COPY pipelines pipelines
RUN pip install --no-cache-dir '.[ray]'

WORKDIR /work
ENTRYPOINT ["recon-grasp"]
CMD ["--help"]
