# tetherd (and the `tether` tool) in a Debian 12 image.
#   docker build -f deploy/container/Dockerfile -t tether:dev .
#   docker run --rm -p 50051:50051 tether:dev                       # simulator
#   docker run --rm --device /dev/tether-uwb -v tether:/var/lib/tether \
#     -v $PWD/deploy/config/fleet-robot.yaml:/etc/tether/tetherd.yaml:ro tether:dev
# The models are fetched at build time (scripts/fetch-models checks their
# sha256 against scripts/models.sha256).
FROM debian:12 AS build
RUN apt-get update && apt-get install -y --no-install-recommends \
      build-essential cmake ninja-build pkg-config git ca-certificates curl \
      libeigen3-dev libabsl-dev libyaml-cpp-dev \
      libprotobuf-dev protobuf-compiler libgrpc++-dev protobuf-compiler-grpc grpc-proto \
      libgtest-dev libgmock-dev libbenchmark-dev \
      libopencv-dev libsqlite3-dev libpq-dev npm \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN scripts/fetch-models \
    && cmake --preset default -B /build -DCMAKE_BUILD_TYPE=Release \
    && cmake --build /build --target tetherd tether

FROM debian:12-slim
RUN apt-get update && apt-get install -y --no-install-recommends \
      libabsl20220623 libyaml-cpp0.7 libprotobuf32 libgrpc++1.51 \
      libopencv-dnn406 libopencv-imgcodecs406 libopencv-imgproc406 libopencv-core406 \
      libsqlite3-0 libpq5 ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --home /var/lib/tether --shell /usr/sbin/nologin tether \
    && install -d -o tether -g tether -m 0700 /var/lib/tether
COPY --from=build /build/server/main/tetherd /build/server/main/tether /usr/local/bin/
COPY --from=build /src/models /usr/local/share/tether/models
COPY deploy/config /etc/tether/examples
WORKDIR /usr/local/share/tether
USER tether
EXPOSE 50051
# gRPC health (grpc.health.v1) is served; probe it with grpc_health_probe or
# the Kubernetes grpc probe.
ENTRYPOINT ["/usr/local/bin/tetherd"]
# 0.0.0.0 needs service.tls in the mounted config (or allow_insecure_remote).
CMD ["--config", "/etc/tether/tetherd.yaml", "--listen", "0.0.0.0:50051"]
