# evomotion service image: multi-stage (dependency layer cached with cargo-chef), slim runtime,
# non-root, carrying the default robot and the shipped snapshots. Inside the container the service
# binds 0.0.0.0:8080 (EVOMOTION_ADDR); mount a volume on /srv/evomotion/db_snapshots to keep
# uploaded and evolved snapshots and job records across containers. On Kubernetes
# (deploy/kubernetes/, read-only root file system) the snapshot directory is an emptyDir seeded
# from /srv/evomotion/db_snapshots instead (docs/DEPLOY.md).
#
#   docker build -t evomotion .
#   docker run --rm -p 8080:8080 -e EVOMOTION_ADMIN_TOKEN=... evomotion

FROM rust:1.95-slim-trixie AS chef
RUN cargo install cargo-chef --locked
WORKDIR /src

FROM chef AS planner
COPY . .
RUN cargo chef prepare --recipe-path recipe.json

FROM chef AS builder
COPY --from=planner /src/recipe.json recipe.json
# dependencies only: this layer is rebuilt when Cargo.toml / Cargo.lock change, not on every edit
RUN cargo chef cook --release --locked --recipe-path recipe.json
COPY . .
RUN cargo build --release --locked --bin evomotion \
 && strip target/release/evomotion

FROM debian:trixie-slim AS runtime
# uid and gid 10001, both fixed: deploy/kubernetes/ runs the pods as runAsUser/runAsGroup/fsGroup 10001
RUN groupadd --system --gid 10001 evomotion \
 && useradd --system --uid 10001 --gid evomotion --home-dir /srv/evomotion --create-home \
      --shell /usr/sbin/nologin evomotion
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
