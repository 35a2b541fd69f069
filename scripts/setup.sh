#!/usr/bin/env bash
# Prepares a fresh Debian machine for episervo: checks the Rust toolchain and, when no Vulkan
# driver is present, installs Mesa's software one (lavapipe). Sourced by scripts/demo and
# scripts/test so that both work on their own; `source scripts/setup.sh` in an interactive shell
# sets the same environment and leaves the shell's options alone.
if [[ "${BASH_SOURCE[0]}" == "$0" ]]; then set -euo pipefail; fi

# Prints why and fails; callers then `return` (sourced) or `exit` (run).
setup_fail() {
    echo "$1" >&2
    return 1
}

if ! command -v cargo >/dev/null 2>&1; then
    setup_fail "episervo needs a Rust toolchain (cargo, rustc >= 1.89); install it with rustup." || return 1 2>/dev/null || exit 1
fi

have_vulkan_driver() {
    # No `grep -q` on a pipe here: under pipefail its early exit fails the pipeline.
    local icds libs
    icds=$(ls /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json 2>/dev/null || true)
    libs=$(ldconfig -p 2>/dev/null || true)
    [ -n "$icds" ] && [[ "$libs" == *libvulkan.so.1* ]]
}

if ! have_vulkan_driver; then
    echo "episervo: no Vulkan driver found; installing Mesa's software driver (lavapipe)" >&2
    sudo_cmd=""
    if [ "$(id -u)" -ne 0 ]; then sudo_cmd="sudo"; fi
    export DEBIAN_FRONTEND=noninteractive
    if ! { $sudo_cmd apt-get update -qq &&
        $sudo_cmd apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 >/dev/null; }; then
        setup_fail "episervo: installing mesa-vulkan-drivers and libvulkan1 failed" || return 1 2>/dev/null || exit 1
    fi
fi

# lavapipe compiles every shader on first dispatch; keep its cache where we may write.
repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export MESA_SHADER_CACHE_DIR="${MESA_SHADER_CACHE_DIR:-${CARGO_TARGET_DIR:-$repo_root/target}/mesa-shader-cache}"
mkdir -p "$MESA_SHADER_CACHE_DIR"

# Mesa's Vulkan window-system code complains on every device when this is unset (headless).
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "${XDG_RUNTIME_DIR}" ]; then
    export XDG_RUNTIME_DIR="${CARGO_TARGET_DIR:-$repo_root/target}/xdg-runtime"
    mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"
fi
