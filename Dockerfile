# syntax=docker/dockerfile:1
# ropetrick: `ropetrick serve` (HTTP API + frontend + worker processes) in one image.
#   docker build -t ropetrick .
#   docker run -p 8080:8080 -v ropetrick-data:/data ropetrick
# The build stage installs torch==2.15.0 from PyPI (the libtorch that tch 0.27 binds) into a venv
# at /opt/torch and links against it (LIBTORCH_USE_PYTORCH=1). cli/build.rs links libtorch with
# --no-as-needed and an rpath to /opt/torch/.../torch/lib, and the torch libraries find the NVIDIA
# wheels through their own RPATH ($ORIGIN/../../nvidia/...), so the runtime stage copies
# torch/lib and nvidia/ to the very same paths: no LD_LIBRARY_PATH needed, CUDA works on a GPU
# host and is simply unused on a CPU one.

ARG RUST_VERSION=1.95
ARG DEBIAN=bookworm

FROM rust:${RUST_VERSION}-${DEBIAN} AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv \
 && rm -rf /var/lib/apt/lists/*
RUN python3 -m venv /opt/torch \
 && /opt/torch/bin/pip install --no-cache-dir --disable-pip-version-check torch==2.15.0
ENV VIRTUAL_ENV=/opt/torch \
    PATH=/opt/torch/bin:$PATH \
    LIBTORCH_USE_PYTORCH=1
WORKDIR /src
COPY . .
# The target dir is a cache mount, so the binary is copied out in the same step.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked -p ropetrick --bin ropetrick \
 && install -D target/release/ropetrick /out/usr/local/bin/ropetrick
# The runtime libraries, at the paths the binary's and libtorch's rpaths name.
RUN SP="$(/opt/torch/bin/python -c 'import site; print(site.getsitepackages()[0])')" \
 && mkdir -p "/out$SP/torch" \
 && cp -a "$SP/torch/lib" "/out$SP/torch/lib" \
 && if [ -d "$SP/nvidia" ]; then cp -a "$SP/nvidia" "/out$SP/nvidia"; fi

FROM debian:${DEBIAN}-slim AS runtime
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates curl libstdc++6 libgomp1 \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /out/ /
# Fail the build here, not at the first job, if a shared library is missing.
RUN ldd /usr/local/bin/ropetrick | (! grep "not found") && ropetrick --version
RUN useradd --uid 10001 --create-home ropetrick \
 && mkdir -p /data && chown ropetrick /data
USER ropetrick
# The SQLite database (WAL) and the artifacts: keep it on a local filesystem, shared only by
# processes on this host.
VOLUME /data
ENV ROPETRICK_DATA_DIR=/data
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD curl -fsS http://127.0.0.1:8080/readyz || exit 1
# SIGTERM stops the server and makes each worker checkpoint and give its job back; allow for
# it with `docker stop -t 90`.
STOPSIGNAL SIGTERM
ENTRYPOINT ["ropetrick"]
CMD ["serve", "--bind", "0.0.0.0:8080", "--data-dir", "/data"]
