#!/usr/bin/env bash
# Makes target/py-torch, a Python venv with the peers of `hugdrl bench td3`:
# PyTorch (CPU use; the wheel on PyPI bundles CUDA libraries, several GB) and
# JAX on the CPU. Not part of the test command: benchmarks are run by hand.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv target/py-torch
target/py-torch/bin/pip install --quiet torch==2.16.0 numpy jax==0.10.2 jaxlib==0.10.2
target/py-torch/bin/python -c "import torch, jax; print('torch', torch.__version__, 'threads', torch.get_num_threads(), 'jax', jax.__version__, jax.devices())"
echo "then: cargo run --release -p hugdrl -- bench td3 --python target/py-torch/bin/python --write docs/benchmarks.md"
