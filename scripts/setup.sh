#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian 12/13 machine: Mesa lavapipe Vulkan (>= 23), an LLVM
# >= 16 for Mitsuba's CPU backend (the Mitsuba world) and .venv.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"

mesa_ok() {
    local v
    v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
    [ -n "$v" ] && dpkg --compare-versions "$v" ge 23 && dpkg -s libvulkan1 >/dev/null 2>&1
}

install_vulkan() {
    . /etc/os-release
    local apt_args=()
    if [ "${VERSION_CODENAME:-}" = "bookworm" ]; then
        # Mesa 22.x lacks descriptorBindingPartiallyBound: take Mesa from the backports suite
        # of the Debian mirror this machine already uses.
        local uri
        uri=$(awk '/^URIs:/ && $2 !~ /security/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
        [ -n "$uri" ] || uri=$(awk '/^deb / && $0 !~ /security/ {print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)
        if [ -z "$uri" ]; then
            echo "setup: no Debian mirror found in /etc/apt/sources.list.d/debian.sources; add bookworm-backports by hand" >&2
            exit 1
        fi
        printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
            "$uri" | $SUDO tee /etc/apt/sources.list.d/wbvs-backports.sources >/dev/null
        apt_args=(-t bookworm-backports)
    fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${apt_args[@]}" mesa-vulkan-drivers libvulkan1 >/dev/null
}

mesa_ok || install_vulkan
mesa_ok || { echo "setup: mesa-vulkan-drivers >= 23 could not be installed" >&2; exit 1; }

# Dr.Jit (Mitsuba) compiles its CPU kernels with the system's libLLVM; Mesa's LLVM 15 aborts
# on them. Debian 12 and 13 both carry libllvm19 in their main suite.
llvm_ok() {
    compgen -G "/usr/lib/*/libLLVM-1[6-9].so*" >/dev/null || compgen -G "/usr/lib/*/libLLVM-[2-9][0-9].so*" >/dev/null
}
if ! llvm_ok; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libllvm19 >/dev/null
fi
llvm_ok || { echo "setup: libllvm19 (LLVM >= 16, for Mitsuba) could not be installed" >&2; exit 1; }

if [ ! -x .venv/bin/python ]; then
    python=$(command -v python3.11 || command -v python3)
    "$python" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null || {
        echo "setup: Python 3.11 is needed (found $("$python" --version 2>&1))" >&2; exit 1; }
    "$python" -m venv .venv
fi
stamp=.venv/.wbvs-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    # pip warns about every missing local index directory of this machine: keep the log readable
    .venv/bin/python -m pip install -q --upgrade pip 2> >(grep -v "is ignored: it is neither" >&2)
    .venv/bin/python -m pip install -q -e ".[dev]" 2> >(grep -v "is ignored: it is neither" >&2)
    # sapien depends on opencv-python; the project uses opencv-python-headless. Both ship
    # the same cv2 module, so reinstall the headless one last to own the cv2 files.
    .venv/bin/python -m pip install -q --force-reinstall --no-deps \
        "opencv-python-headless==$(.venv/bin/python -m pip show opencv-python-headless | awk '/^Version/ {print $2}')"
    touch "$stamp"
fi
echo "setup: ready (.venv, $(dpkg-query -W -f='mesa-vulkan-drivers ${Version}' mesa-vulkan-drivers))"
