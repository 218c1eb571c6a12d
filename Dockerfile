# evomotion service image: multi-stage, built with no network at all, slim runtime, non-root,
# carrying the default robot and the shipped snapshots. Inside the container the service binds
# 0.0.0.0:8080 (EVOMOTION_ADDR); mount a volume on /srv/evomotion/db_snapshots to keep uploaded
# and evolved snapshots and job records across containers. On Kubernetes (deploy/kubernetes/,
# read-only root file system) the snapshot directory is an emptyDir on /var/lib/evomotion/snapshots
# seeded from /srv/evomotion/db_snapshots instead (docs/DEPLOY.md).
#
# The crates come from a vendored tree in the build context, made once per Cargo.lock:
#
#   cargo vendor --locked vendor >/dev/null
#   docker build --network none -t evomotion .
#   docker run --rm -p 8080:8080 -e EVOMOTION_ADMIN_TOKEN=... evomotion
#
# scripts/image_check.sh does all of it (and makes the two base images from Debian's packages where
# no registry is reachable), then runs the image as a user runs it.

FROM rust:1.95-slim-trixie AS builder
WORKDIR /src
# crates-io replaced by the vendored tree: the build reads nothing from the network
COPY vendor/ vendor/
RUN mkdir -p .cargo && printf '%s\n' \
      '[source.crates-io]' 'replace-with = "vendored-sources"' \
      '[source.vendored-sources]' 'directory = "vendor"' \
      '[net]' 'offline = true' > .cargo/config.toml
COPY Cargo.toml Cargo.lock ./
COPY core/Cargo.toml core/
# The dependency layer: the dependencies built for empty crates of the same manifests (the
# workspace's root package, the service, and its member core/, the domain core; the root's bench
# targets as empty files, so that the manifest loads). Rebuilt when a Cargo.toml, Cargo.lock or
# the vendored tree change, not when the sources do; the empty crates' own outputs are removed so
# that the real sources below are always compiled.
RUN mkdir -p src benches core/src \
 && echo 'fn main() {}' > src/main.rs && echo '//! empty' > src/lib.rs \
 && echo '//! empty' > core/src/lib.rs \
 && for bench in $(sed -n '/^\[\[bench\]\]/{n;s/^name = "\(.*\)"$/\1/p}' Cargo.toml); do \
      echo 'fn main() {}' > "benches/$bench.rs"; done \
 && cargo build --release --locked --offline --bin evomotion \
 && rm -rf src core/src target/release/evomotion target/release/deps/evomotion-* \
      target/release/deps/libevomotion-* target/release/.fingerprint/evomotion-* \
      target/release/deps/evomotion_core-* target/release/deps/libevomotion_core-*
# what the binary is built from: the sources of both crates and the files they include (the
# OpenAPI document and the default robot)
COPY core/src/ core/src/
COPY src/ src/
COPY openapi/ openapi/
COPY robots/ robots/
RUN cargo build --release --locked --offline --bin evomotion \
 && strip target/release/evomotion

FROM debian:trixie-slim AS runtime
# uid and gid 10001, both fixed: deploy/kubernetes/ runs the pods as runAsUser/runAsGroup/fsGroup
# 10001. /var/lib/evomotion/snapshots is the Kubernetes snapshot directory; made here, owned by the
# service, so that a volume mounted there is writable by it under plain Docker too
RUN groupadd --system --gid 10001 evomotion \
 && useradd --system --uid 10001 --gid evomotion --home-dir /srv/evomotion --create-home \
      --shell /usr/sbin/nologin evomotion \
 && install -d -o 10001 -g 10001 /var/lib/evomotion /var/lib/evomotion/snapshots
WORKDIR /srv/evomotion
COPY --from=builder /src/target/release/evomotion /usr/local/bin/evomotion
COPY --chown=evomotion:evomotion robots/ robots/
COPY --chown=evomotion:evomotion db_snapshots/ db_snapshots/
# numeric, so that a runtime can tell it is not root (Kubernetes runAsNonRoot)
USER 10001:10001
ENV EVOMOTION_ADDR=0.0.0.0:8080 \
    EVOMOTION_SNAPSHOT_DIR=/srv/evomotion/db_snapshots \
    EVOMOTION_LOG_FORMAT=json \
    RUST_LOG=info
EXPOSE 8080
VOLUME ["/srv/evomotion/db_snapshots"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["evomotion", "serve"]
