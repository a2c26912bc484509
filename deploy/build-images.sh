#!/usr/bin/env bash
# Builds the meshslam container images locally, with no image registry and no base image:
# each image is a minimal root filesystem assembled here (one binary, the health probe, the
# shared libraries `ldd` lists, /etc/passwd and /etc/group, a store directory) and loaded
# with `docker import`. See deploy/README.md.
#
#   bash deploy/build-images.sh              # debug binaries (the ones `cargo test` builds)
#   bash deploy/build-images.sh --release    # release binaries (for real deployments)
#   bash deploy/build-images.sh --bin-dir DIR [--tag TAG]   # binaries already built in DIR
#
# Images: meshslam-agent, meshslam-relay, meshslam-console, meshslam-sim, tagged TAG
# (default `dev` for debug, `release` for --release). An image whose inputs (binaries,
# libraries, this script: size, mtime, path) did not change is kept (label meshslam.inputs), so a
# second run takes ~3 s. A replaced image is removed (no dangling images).
#
# Debug builds reuse the test build: `cargo test --workspace --locked --no-run` resolves
# features exactly like the test run (a `cargo build -p ...` would not, and would compile
# zenoh again). Binaries are copied with their debug info stripped (symbols kept).
set -euo pipefail
cd "$(dirname "$0")/.."

profile=debug
bin_dir=""
tag=""
while [ $# -gt 0 ]; do
    case "$1" in
        --release) profile=release ;;
        --bin-dir) bin_dir="$2"; shift ;;
        --tag) tag="$2"; shift ;;
        -h|--help) sed -n '2,18p' "$0"; exit 0 ;;
        *) echo "build-images.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
    shift
done
[ -n "$tag" ] || { [ "$profile" = release ] && tag=release || tag=dev; }

for tool in docker ldd strip tar sha256sum stat; do
    command -v "$tool" >/dev/null 2>&1 || { echo "build-images.sh: $tool not found" >&2; exit 1; }
done
docker info >/dev/null 2>&1 || { echo "build-images.sh: the Docker daemon does not answer (docker info)" >&2; exit 1; }

if [ -z "$bin_dir" ]; then
    target_dir="${CARGO_TARGET_DIR:-target}"
    if [ "$profile" = release ]; then
        cargo build --workspace --locked --release --bins
    else
        cargo test --workspace --locked --no-run
    fi
    bin_dir="$target_dir/$profile"
fi

# The uid/gid the nodes run as inside the containers (not root).
uid=10001
script_sum=$(sha256sum "$0" | cut -d' ' -f1)

# build_image NAME BINARY: one image `NAME:$tag` running BINARY as its entrypoint.
build_image() {
    local name="$1" bin="$2"
    local image="$name:$tag"
    local files=("$bin_dir/$bin" "$bin_dir/meshslam-health")
    local f
    for f in "${files[@]}"; do
        [ -x "$f" ] || { echo "build-images.sh: $f is missing (build the workspace first)" >&2; exit 1; }
    done
    # Every shared library the binaries load, as absolute paths (the loader included).
    local libs
    libs=$(ldd "${files[@]}" | awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// && $1 !~ /:$/ { print $1 }' | sort -u)

    local inputs
    # Size, mtime and path of every input (hashing ~1.5 GB of debug binaries takes ~25 s on a
    # loaded 2-core machine; cargo rewrites a binary whenever it relinks it).
    inputs=$( { echo "$script_sum $uid"; stat -L -c '%s %Y %n' "${files[@]}" $libs; } | sha256sum | cut -d' ' -f1)
    local old
    old=$(docker image inspect -f '{{.Id}}' "$image" 2>/dev/null || true)
    if [ -n "$old" ] && [ "$(docker image inspect -f '{{index .Config.Labels "meshslam.inputs"}}' "$image")" = "$inputs" ]; then
        echo "$image: up to date ($(docker image inspect -f '{{.Size}}' "$image" | awk '{ printf "%.1f MB", $1 / 1e6 }'))"
        return
    fi

    local root
    root=$(mktemp -d)
    # shellcheck disable=SC2064
    trap "rm -rf '$root'" RETURN
    mkdir -p "$root/usr/local/bin" "$root/etc/meshslam" "$root/var/lib/meshslam" "$root/tmp" \
        "$root/proc" "$root/sys" "$root/dev"
    chmod 1777 "$root/tmp"
    for f in "${files[@]}"; do
        strip --strip-debug -o "$root/usr/local/bin/$(basename "$f")" "$f"
    done
    local lib
    for lib in $libs; do
        mkdir -p "$root$(dirname "$lib")"
        cp -L "$lib" "$root$lib"
    done
    printf 'root:x:0:0:root:/root:/nonexistent\nmeshslam:x:%d:%d:meshslam:/var/lib/meshslam:/nonexistent\n' "$uid" "$uid" >"$root/etc/passwd"
    printf 'root:x:0:\nmeshslam:x:%d:\n' "$uid" >"$root/etc/group"
    printf 'hosts: files dns\n' >"$root/etc/nsswitch.conf"
    chown -R "$uid:$uid" "$root/var/lib/meshslam" 2>/dev/null \
        || echo "note: not root: /var/lib/meshslam in $image stays root-owned (the store volume needs -u 0)"

    tar --numeric-owner -C "$root" -c . | docker import \
        --change "ENTRYPOINT [\"/usr/local/bin/$bin\"]" \
        --change "USER $uid:$uid" \
        --change "WORKDIR /var/lib/meshslam" \
        --change "ENV RUST_LOG=info,zenoh=warn" \
        --change "LABEL meshslam.inputs=$inputs" \
        --change "LABEL org.opencontainers.image.title=$name" \
        - "$image" >/dev/null
    if [ -n "$old" ] && [ "$old" != "$(docker image inspect -f '{{.Id}}' "$image")" ]; then
        docker rmi "$old" >/dev/null 2>&1 || echo "note: the previous $image ($old) is still in use; remove it later"
    fi
    echo "$image: built ($(docker image inspect -f '{{.Size}}' "$image" | awk '{ printf "%.1f MB", $1 / 1e6 }'))"
}

build_image meshslam-agent meshslam-agent
build_image meshslam-relay meshslam-relay
build_image meshslam-console meshslam-console
build_image meshslam-sim meshslam-sim
