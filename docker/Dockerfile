# graspose: REST + gRPC service image.  Multi-stage: build wheels, then a slim non-root runtime.
#   docker build -f docker/Dockerfile -t graspose .
#   docker run -p 8080:8080 -p 50051:50051 graspose
FROM python:3.11-slim AS build
WORKDIR /src
# the solver's kernels are C (docs/kernels.md): the build stage compiles them; the runtime needs no compiler
RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends gcc libc6-dev \
 && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml setup.py README.md ./
COPY service ./service
COPY memory_store ./memory_store
# graspose and its pose memory (memory_store/, a distribution of its own), with every dependency
RUN python -m pip install --no-cache-dir --upgrade pip wheel \
 && python -m pip wheel --no-cache-dir --wheel-dir /wheels ./memory_store .

FROM python:3.11-slim AS runtime
RUN useradd --create-home --uid 10001 graspose
COPY --from=build /wheels /wheels
RUN python -m venv /opt/graspose \
 && /opt/graspose/bin/pip install --no-cache-dir /wheels/*.whl \
 && rm -rf /wheels
USER graspose
ENV PATH=/opt/graspose/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    GRASPOSE_HOST=0.0.0.0 \
    GRASPOSE_PORT=8080
EXPOSE 8080 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8080/readyz', timeout=2).status == 200 else 1)"]
ENTRYPOINT ["graspose", "serve"]
CMD ["--grpc-port", "50051"]
