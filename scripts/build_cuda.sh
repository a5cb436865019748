#!/usr/bin/env bash
# Builds selectfusion with the CUDA backend on a machine without a GPU or a system CUDA
# toolkit: the CUDA compiler, runtime headers and CCCL come from PyPI (one CUDA root), then
# `cargo build --release --features cuda` (or the features given) runs in its own target
# folder so the CPU build stays warm.
#   scripts/build_cuda.sh [features]      (default: cuda; e.g. "cuda cudnn")
# CUDA_COMPUTE_CAP picks the GPU generation the kernels are compiled for (default 90, H100).
set -euo pipefail
cd "$(dirname "$0")/.."
features="${1:-cuda}"
toolkit="${CUDA_TOOLKIT_DIR:-.cuda-toolkit}"
# CUDA 13's PyPI wheels carry the whole compiler driver (nvcc, cudafe++, ptxas, nvlink) under
# nvidia/cu13/ (the -cu12 ones only ptxas), and the runtime headers and CCCL beside it.
# Pinned to 13.4, the newest toolkit candle's cudarc 0.19 knows (nvcc, its NVVM and CRT together).
cuda="${CUDA_PYPI_VERSION:-13.4.*}"
packages=("nvidia-cuda-nvcc==$cuda" "nvidia-nvvm==$cuda" "nvidia-cuda-crt==$cuda"
    "nvidia-cuda-runtime==$cuda" nvidia-cuda-cccl)
if [[ "$features" == *cudnn* ]]; then packages+=(nvidia-cudnn-cu13); fi
rm -rf "$toolkit/pip"
python3 -m pip install --quiet --target "$toolkit/pip" "${packages[@]}"
root="$PWD/$toolkit/pip/nvidia/cu13"
[ -x "$root/bin/nvcc" ] || { echo "no nvcc under $root" >&2; exit 1; }
[ -e "$root/lib64" ] || ln -s lib "$root/lib64"
# PyPI ships versioned libraries only; the linker looks for the plain names too.
for lib in "$root"/lib/lib*.so.*; do
    [ -e "$lib" ] || continue
    plain="${lib%%.so.*}.so"
    [ -e "$plain" ] || ln -s "$(basename "$lib")" "$plain"
done
export CUDA_ROOT="$root" CUDA_PATH="$root" CUDA_HOME="$root"
export PATH="$root/bin:$PATH"
export LD_LIBRARY_PATH="$root/lib64:${LD_LIBRARY_PATH:-}"
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
nvcc --version | tail -2
# candle links cudarc against the driver (libcuda) and cuBLAS, cuRAND and NVRTC. The libraries
# come from PyPI; the driver comes with the NVIDIA kernel module, so on a machine without it the
# binary links against a stub libcuda instead, as the CUDA toolkit's own lib64/stubs does: every
# driver entry point that the toolkit's cuda.h declares, each returning
# CUDA_ERROR_STUB_LIBRARY (34). The stub's soname is the driver's (libcuda.so.1), so on a
# machine with a GPU the binary loads the real driver; here it runs with the stub on
# LD_LIBRARY_PATH, and `--device cuda` fails with candle's error.
python3 -m pip install --quiet --target "$toolkit/pip" "nvidia-cublas" "nvidia-curand" \
    "nvidia-cuda-nvrtc==$cuda"
for lib in "$root"/lib/lib*.so.*; do
    plain="${lib%%.so.*}.so"
    [ -e "$plain" ] || ln -s "$(basename "$lib")" "$plain"
done
if ! ldconfig -p 2>/dev/null | grep -q "libcuda\.so"; then
    stubs="$root/lib/stubs"
    mkdir -p "$stubs"
    gcc -E -P "$root/include/cuda.h" | grep -oP '\bCUresult\s+\Kcu\w+(?=\s*\()' | sort -u |
        awk '{ print "int " $1 "(void) { return 34; }" }' > "$stubs/libcuda_stub.c"
    gcc -shared -fPIC -Wl,-soname,libcuda.so.1 -o "$stubs/libcuda.so" "$stubs/libcuda_stub.c"
    ln -sf libcuda.so "$stubs/libcuda.so.1"
    echo "no NVIDIA driver here: linking against a stub libcuda ($(wc -l < "$stubs/libcuda_stub.c") entry points)"
fi
cargo build --release --features "$features" --target-dir target/cuda
echo "built target/cuda/release/selectfusion with features: $features"
if [ -n "${stubs:-}" ]; then
    echo "to run it here (CPU only): LD_LIBRARY_PATH=$stubs:$root/lib target/cuda/release/selectfusion ..."
fi
