# lanebus: one image for every role (router, coordinator/learner, recorder, actor, monitor).
# Build from the repository root:   docker build -f deploy/docker/Dockerfile -t lanebus:latest .
# Run a role:                       docker run --rm lanebus:latest actor --bus.connect tcp/ROUTER:7447 --run NAME
FROM python:3.12-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1

# torch's CPU build first, from PyTorch's CPU index: `pip install .` then finds torch==2.13.0 installed
# and pulls no CUDA build (several GB)
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0

WORKDIR /opt/lanebus
COPY pyproject.toml README.md ./
COPY common ./common
COPY actors ./actors
COPY learner ./learner
COPY deploy ./deploy
RUN pip install . && python -c "import torch; assert torch.__version__.startswith('2.13.0'), torch.__version__"

# the Zenoh configs of deploy/zenoh/; their secrets/ paths are relative to the working directory,
# so a role started here finds /etc/lanebus/secrets (mount the CA, certificates and users.txt there)
RUN mkdir -p /etc/lanebus/secrets /runs /archive && cp -r deploy/zenoh /etc/lanebus/zenoh \
    && useradd --create-home --uid 10001 --user-group lanebus && chown lanebus:lanebus /runs /archive
USER lanebus
WORKDIR /etc/lanebus
VOLUME ["/runs", "/archive"]
EXPOSE 7447
ENTRYPOINT ["lanebus"]
CMD ["--help"]
