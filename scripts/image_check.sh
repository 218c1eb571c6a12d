#!/usr/bin/env bash
# The service image, built from the repository's Dockerfile with no network and run as a user runs
# it. Installs Debian's docker.io and debootstrap when they are missing (root with apt-get), starts
# a Docker daemon of its own when none answers (and stops it after), makes the two base images
# from Debian's packages when they are not present (no registry is reachable here; the images stay
# in the daemon's storage for the next run), vendors the crates (`cargo vendor`, into the ignored
# vendor/), builds `docker build --network none -t $IMAGE .`, then checks:
#   - /readyz, and /generate answers byte-identical to the host binary's for the same requests;
#   - the service runs as uid 10001, with a read-only root file system and the snapshot directory
#     on a volume, and as deploy/kubernetes/ runs it (an init container seeding an empty directory);
#   - a snapshot uploaded to the volume survives a new container on the same volume;
#   - SIGTERM: the request in flight gets its whole answer and the container exits 0 within the
#     grace period;
#   - the image's name agrees with deploy/kubernetes/, and its size over its base (target 40 MB).
# Leaves the image $IMAGE (default evomotion:latest) in the daemon.
#
#   IMAGE=evomotion:latest HOST_BIN=target/debug/evomotion scripts/image_check.sh
#
# IMAGE_BUILD_CPU_SHARES=N: the build's containers' CPU weight (default 1024, as any process);
# scripts/test.sh runs this check beside the tests with 2, so the image builds on the CPU the
# tests leave idle. IMAGE_CHECK_WAIT_FOR=FILE: before the checks that need the host binary, wait
# until FILE exists and says `ready` (the suite writes it once `cargo test` has built and passed).
set -euo pipefail
cd "$(dirname "$0")/.."

IMAGE=${IMAGE:-evomotion:latest}
HOST_BIN=${HOST_BIN:-${CARGO_TARGET_DIR:-target}/debug/evomotion}
RUST_BASE=rust:1.95-slim-trixie
RUNTIME_BASE=debian:trixie-slim
SUITE=trixie
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
TOKEN=image-check-token
GRACE_SECS=20
SIZE_TARGET_MB=40

say() { printf '  %s\n' "$*"; }
fail() { printf 'image check FAILED: %s\n' "$*" >&2; exit 1; }

work=$(mktemp -d)
containers=()
volumes=()
own_daemon_pid=
cleanup() {
  set +e
  for c in "${containers[@]}"; do docker rm -f "$c" >/dev/null 2>&1; done
  for v in "${volumes[@]}"; do docker volume rm -f "$v" >/dev/null 2>&1; done
  [ -n "${host_pid:-}" ] && kill "$host_pid" 2>/dev/null && wait "$host_pid" 2>/dev/null
  if [ -n "$own_daemon_pid" ]; then
    kill "$own_daemon_pid" 2>/dev/null
    for _ in $(seq 100); do kill -0 "$own_daemon_pid" 2>/dev/null || break; sleep 0.1; done
  fi
  rm -rf "$work"
}
trap cleanup EXIT
trap 'exit 143' TERM INT HUP

# ---- the tools -------------------------------------------------------------------------------
missing=()
command -v dockerd >/dev/null || [ -x /usr/sbin/dockerd ] || missing+=(docker.io)
command -v debootstrap >/dev/null || [ -x /usr/sbin/debootstrap ] || missing+=(debootstrap)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "image check skipped: ${missing[*]} missing and not root with apt-get"; exit 0
  fi
fi
export PATH="$PATH:/usr/sbin:/sbin"

# ---- a daemon that answers -------------------------------------------------------------------
if docker info >/dev/null 2>&1; then
  say "using the Docker daemon that answers at ${DOCKER_HOST:-the default socket}"
else
  [ "$(id -u)" -eq 0 ] || { echo "image check skipped: no Docker daemon answers and not root to start one"; exit 0; }
  sock_dir=/run/evomotion-image-check
  mkdir -p "$sock_dir"
  export DOCKER_HOST="unix://$sock_dir/docker.sock"
  # no bridge and no iptables: the containers run on the host's network (loopback ports), which is
  # all this check needs and all a sandbox without NAT allows. The data root is the default one,
  # so that the base images and the dependency layer are kept for the next run.
  for driver in overlay2 vfs; do
    dockerd --host "$DOCKER_HOST" --pidfile "$sock_dir/docker.pid" --exec-root "$sock_dir/exec" \
      --iptables=false --ip-masq=false --bridge=none --storage-driver "$driver" \
      >"$work/dockerd-$driver.log" 2>&1 &
    own_daemon_pid=$!
    for _ in $(seq 150); do
      docker info >/dev/null 2>&1 && break
      kill -0 "$own_daemon_pid" 2>/dev/null || break
      sleep 0.2
    done
    if docker info >/dev/null 2>&1; then say "started dockerd ($driver storage)"; break; fi
    kill "$own_daemon_pid" 2>/dev/null; wait "$own_daemon_pid" 2>/dev/null || true
    own_daemon_pid=
    tail -n 5 "$work/dockerd-$driver.log" >&2
  done
  [ -n "$own_daemon_pid" ] || fail "dockerd did not start with overlay2 or vfs storage"
fi

# ---- the base images, from Debian's packages -------------------------------------------------
if ! docker image inspect "$RUNTIME_BASE" >/dev/null 2>&1 || ! docker image inspect "$RUST_BASE" >/dev/null 2>&1; then
  root="$work/root"
  say "debootstrap --variant=minbase $SUITE (the base images are not present)"
  nice -n 10 debootstrap --variant=minbase "$SUITE" "$root" "$MIRROR" >"$work/debootstrap.log" 2>&1 \
    || { tail -n 20 "$work/debootstrap.log" >&2; fail "debootstrap $SUITE from $MIRROR"; }
  rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin "$root"/var/cache/apt/archives/*.deb
  if ! docker image inspect "$RUNTIME_BASE" >/dev/null 2>&1; then
    tar -C "$root" --exclude=./usr/share/doc --exclude=./usr/share/man --exclude=./usr/share/info \
      --exclude='./usr/share/locale/*' -c . \
      | docker import --change 'CMD ["bash"]' - "$RUNTIME_BASE" >/dev/null
    say "made $RUNTIME_BASE"
  fi
  if ! docker image inspect "$RUST_BASE" >/dev/null 2>&1; then
    # Debian's C toolchain (for the crates that build C: zstd-sys) in the same root, and this
    # machine's Rust toolchain under /usr/local, as the official rust images carry it
    cp /etc/resolv.conf "$root/etc/resolv.conf"
    chroot "$root" apt-get update -qq >"$work/chroot-apt.log" 2>&1
    DEBIAN_FRONTEND=noninteractive nice -n 10 chroot "$root" apt-get install -y -qq --no-install-recommends \
      gcc libc6-dev ca-certificates >>"$work/chroot-apt.log" 2>&1 \
      || { tail -n 20 "$work/chroot-apt.log" >&2; fail "gcc libc6-dev in the $SUITE root"; }
    rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/archives/*.deb
    : >"$root/etc/resolv.conf"
    sysroot=$(rustc --print sysroot)
    mkdir -p "$root/usr/local/bin" "$root/usr/local/lib" "$root/usr/local/cargo/bin"
    cp -a "$sysroot"/bin/{cargo,rustc,rustdoc} "$root/usr/local/bin/"
    tar -C "$sysroot/lib" --exclude=./rustlib/src -c . | tar -C "$root/usr/local/lib" -x
    [ -d "$sysroot/libexec" ] && cp -a "$sysroot/libexec" "$root/usr/local/"
    # (the chroot has no /proc, through which the loader finds the toolchain's $ORIGIN/../lib;
    # a container has one)
    rustc_version=$(chroot "$root" env LD_LIBRARY_PATH=/usr/local/lib /usr/local/bin/rustc --version) \
      || fail "the copied Rust toolchain does not run in the $SUITE root"
    tar -C "$root" -c . | docker import \
      --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
      --change 'ENV CARGO_HOME=/usr/local/cargo' --change 'CMD ["bash"]' - "$RUST_BASE" >/dev/null
    say "made $RUST_BASE ($rustc_version)"
  fi
  rm -rf "$root"
else
  say "base images present: $RUST_BASE, $RUNTIME_BASE"
fi

# ---- the build, with no network --------------------------------------------------------------
say "cargo vendor --locked vendor"
cargo vendor --locked --offline vendor >/dev/null 2>"$work/vendor.log" \
  || cargo vendor --locked vendor >/dev/null 2>"$work/vendor.log" \
  || { tail -n 20 "$work/vendor.log" >&2; fail "cargo vendor"; }
say "docker build --network none -t $IMAGE ."
start=$(date +%s)
docker build --network none --cpu-shares "${IMAGE_BUILD_CPU_SHARES:-1024}" -t "$IMAGE" . >"$work/build.log" 2>&1 \
  || { tail -n 40 "$work/build.log" >&2; fail "docker build"; }
say "built in $(( $(date +%s) - start )) s ($(grep -c 'Using cache' "$work/build.log" || true) steps from the cache)"

# ---- the image's name and size ---------------------------------------------------------------
name=${IMAGE%%:*}; tag=${IMAGE##*:}; [ "$tag" = "$IMAGE" ] && tag=latest
grep -qE "^\s+image: $name$" deploy/kubernetes/deployment.yaml \
  || fail "deploy/kubernetes/deployment.yaml does not run the image $name"
grep -qE "^\s+image: $name$" deploy/kubernetes/evolve-cronjob.yaml \
  || fail "deploy/kubernetes/evolve-cronjob.yaml does not run the image $name"
awk -v n="$name" -v t="$tag" '/- name:/ {hit = ($3 == n)} hit && /newTag:/ {found = ($2 == t)} END {exit !found}' \
  deploy/kubernetes/kustomization.yaml \
  || fail "deploy/kubernetes/kustomization.yaml does not set $name to the tag $tag"
image_bytes=$(docker image inspect -f '{{.Size}}' "$IMAGE")
base_bytes=$(docker image inspect -f '{{.Size}}' "$RUNTIME_BASE")
over_mb=$(( (image_bytes - base_bytes + 999999) / 1000000 ))
say "$IMAGE: $(( image_bytes / 1000000 )) MB, $over_mb MB over $RUNTIME_BASE (target <= $SIZE_TARGET_MB MB)"
[ "$over_mb" -le "$SIZE_TARGET_MB" ] || fail "the image is $over_mb MB over its base, more than $SIZE_TARGET_MB MB"

# ---- running it ------------------------------------------------------------------------------
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
wait_ready() { # url what
  for _ in $(seq 300); do
    [ "$(curl -s -o /dev/null -w '%{http_code}' "$1/readyz")" = 200 ] && return 0
    sleep 0.1
  done
  return 1
}
# run NAME PORT [docker run options...]: the image as a service on the host's loopback
run() {
  local cname=$1 port=$2; shift 2
  containers+=("$cname")
  # a container of this name left by a run killed before its cleanup (the daemon keeps it)
  docker rm -f "$cname" >/dev/null 2>&1 || true
  docker run -d --name "$cname" --network host --read-only --tmpfs /tmp \
    -e EVOMOTION_ADDR="127.0.0.1:$port" -e EVOMOTION_ADMIN_TOKEN="$TOKEN" \
    -e EVOMOTION_SHUTDOWN_GRACE_SECS="$GRACE_SECS" "$@" "$IMAGE" >/dev/null
  wait_ready "http://127.0.0.1:$port" || { docker logs "$cname" 2>&1 | tail -n 20 >&2; fail "$cname: /readyz not ready in 30 s"; }
}

volume="evomotion-image-check-$$"
volumes+=("$volume")
docker volume create "$volume" >/dev/null
port=$(free_port)
run evomotion-check-a "$port" -v "$volume:/srv/evomotion/db_snapshots"
url="http://127.0.0.1:$port"
say "/readyz ready (read-only root, snapshot directory on the volume $volume)"

uid=$(docker exec evomotion-check-a sh -c "awk '/^Uid:/ {print \$2}' /proc/1/status")
[ "$uid" = 10001 ] || fail "the service runs as uid $uid, not 10001"
say "runs as uid $uid"
docker exec evomotion-check-a sh -c 'touch /probe' 2>/dev/null && fail "the root file system is writable"
say "the root file system is read-only"

# the same requests to the host binary and to the image
if [ -n "${IMAGE_CHECK_WAIT_FOR:-}" ]; then
  say "waiting for the host binary ($IMAGE_CHECK_WAIT_FOR)"
  until [ -e "$IMAGE_CHECK_WAIT_FOR" ]; do sleep 2; done
  [ "$(cat "$IMAGE_CHECK_WAIT_FOR")" = ready ] || fail "the suite stopped before its host binary was built and tested"
fi
[ -x "$HOST_BIN" ] || fail "no host binary at $HOST_BIN (cargo build first, or set HOST_BIN)"
host_dir="$work/host-snapshots"; mkdir -p "$host_dir"; cp db_snapshots/*.json "$host_dir/"
host_port=$(free_port)
"$HOST_BIN" serve --addr "127.0.0.1:$host_port" --snapshot-dir "$host_dir" >"$work/host.log" 2>&1 &
host_pid=$!
wait_ready "http://127.0.0.1:$host_port" || { tail -n 20 "$work/host.log" >&2; fail "the host binary is not ready"; }
requests=(
  '/generate' '{"target": [0.45, -0.09, 0.08]}'
  '/generate' '{"target": [0.40, -0.15, 0.12], "duration": 1.5, "rate_hz": 100}'
  '/generate' '{"target": [0.42, -0.05, 0.05], "optimize": true}'
  '/generate/batch' '{"requests": [{"target": [0.45, -0.09, 0.08]}, {"target": [0.40, -0.12, 0.10], "rate_hz": 50}]}'
  '/generate' '{"target": [0.3, 0.1]}'
)
for ((i = 0; i < ${#requests[@]}; i += 2)); do
  route=${requests[i]} body=${requests[i+1]}
  for accept in application/json application/cbor; do
    curl -s -o "$work/host.out" -w '%{http_code}' -X POST "http://127.0.0.1:$host_port$route" \
      -H 'content-type: application/json' -H "accept: $accept" -d "$body" >"$work/host.code"
    curl -s -o "$work/image.out" -w '%{http_code}' -X POST "$url$route" \
      -H 'content-type: application/json' -H "accept: $accept" -d "$body" >"$work/image.code"
    cmp -s "$work/host.code" "$work/image.code" && cmp -s "$work/host.out" "$work/image.out" \
      || fail "POST $route ($accept) $body: the image answered $(cat "$work/image.code") ($(wc -c <"$work/image.out") bytes), the host binary $(cat "$work/host.code") ($(wc -c <"$work/host.out") bytes)"
    say "POST $route ($accept, $(cat "$work/image.code"), $(wc -c <"$work/image.out") bytes): byte-identical to the host binary's"
  done
done

# an uploaded snapshot survives a new container on the same volume
"$HOST_BIN" evolve --from db_snapshots/human.json --generations 1 --threads 2 --id image-check-upload \
  --out "$work/upload.json" >"$work/evolve.log" 2>&1 || { tail -n 20 "$work/evolve.log" >&2; fail "evolve for the upload"; }
code=$(curl -s -o "$work/upload.out" -w '%{http_code}' -X POST "$url/snapshots" -H "authorization: Bearer $TOKEN" \
  -H 'content-type: application/json' --data-binary @"$work/upload.json")
[ "$code" = 201 ] || [ "$code" = 200 ] || fail "POST /snapshots answered $code: $(cat "$work/upload.out")"
code=$(curl -s -o "$work/activate.out" -w '%{http_code}' -X POST "$url/snapshots/image-check-upload/activate" \
  -H "authorization: Bearer $TOKEN")
[ "$code" = 200 ] || fail "activate answered $code: $(cat "$work/activate.out")"
say "uploaded and activated image-check-upload"
docker stop -t "$GRACE_SECS" evomotion-check-a >/dev/null
port=$(free_port)
run evomotion-check-b "$port" -v "$volume:/srv/evomotion/db_snapshots"
url="http://127.0.0.1:$port"
curl -sf "$url/snapshots/image-check-upload" >/dev/null || fail "the uploaded snapshot is gone in a new container on the same volume"
active=$(curl -s "$url/readyz" | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["snapshot"]["id"])')
[ "$active" = image-check-upload ] || { fail "a new container on the volume answers from $active, not the activated image-check-upload"; }
say "a new container on the same volume has it, active"

# SIGTERM with a request in flight: the request is held in its handler with Expect: 100-continue,
# the body sent only once the listener refuses connections (the service is shutting down)
python3 - "$port" evomotion-check-b "$GRACE_SECS" <<'EOF' || fail "SIGTERM with a request in flight"
import json, socket, subprocess, sys, time
port, name, grace = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
body = json.dumps({"target": [0.45, -0.09, 0.08]}).encode()
s = socket.create_connection(("127.0.0.1", port), timeout=30)
s.sendall(b"POST /generate HTTP/1.1\r\nHost: check\r\nContent-Type: application/json\r\n"
          b"Expect: 100-continue\r\nContent-Length: %d\r\n\r\n" % len(body))
interim = s.recv(4096)
assert interim.startswith(b"HTTP/1.1 100"), interim
started = time.monotonic()
subprocess.run(["docker", "kill", "--signal", "TERM", name], check=True, stdout=subprocess.DEVNULL)
while True:  # until the listener is closed
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except ConnectionRefusedError:
        break
    except ConnectionResetError:
        pass
    assert time.monotonic() - started < 10, "the listener still accepts 10 s after SIGTERM"
    time.sleep(0.01)
s.sendall(body)
answer = b""
while True:
    chunk = s.recv(65536)
    if not chunk:
        break
    answer += chunk
head, _, rest = answer.partition(b"\r\n\r\n")
assert head.startswith(b"HTTP/1.1 200"), head
assert b"content-length" in head.lower(), head
length = int([l.split(b":")[1] for l in head.split(b"\r\n") if l.lower().startswith(b"content-length")][0])
assert len(rest) == length, (len(rest), length)
json.loads(rest)
code = int(subprocess.run(["docker", "wait", name], check=True, capture_output=True, text=True).stdout)
took = time.monotonic() - started
assert code == 0, f"the container exited {code}"
assert took < grace, f"the container took {took:.1f} s to exit, the grace period is {grace} s"
print(f"  SIGTERM: the request in flight got its whole answer ({length} bytes); exit 0 in {took:.1f} s")
EOF

# as deploy/kubernetes/ runs it: an init container copies the image's snapshots into an empty
# directory, the service serves that directory, root file system read-only in both
kube_volume="evomotion-image-check-kube-$$"
volumes+=("$kube_volume")
docker volume create "$kube_volume" >/dev/null
containers+=(evomotion-check-init)
docker rm -f evomotion-check-init >/dev/null 2>&1 || true
docker run --name evomotion-check-init --read-only -v "$kube_volume:/var/lib/evomotion/snapshots" \
  --entrypoint sh "$IMAGE" -c 'cp /srv/evomotion/db_snapshots/*.json /var/lib/evomotion/snapshots/' \
  || fail "the init container's copy, as in deploy/kubernetes/deployment.yaml"
port=$(free_port)
run evomotion-check-kube "$port" -v "$kube_volume:/var/lib/evomotion/snapshots" \
  -e EVOMOTION_SNAPSHOT_DIR=/var/lib/evomotion/snapshots
code=$(curl -s -o /dev/null -w '%{http_code}' -X POST "http://127.0.0.1:$port/generate" \
  -H 'content-type: application/json' -d '{"target": [0.45, -0.09, 0.08]}')
[ "$code" = 200 ] || fail "as deploy/kubernetes/ runs it, /generate answered $code"
say "as deploy/kubernetes/ runs it (seeded snapshot directory, read-only root): /generate 200"

echo "image check passed: $IMAGE"
