#!/usr/bin/env bash
# Makes target/py-torch, a Python venv with PyTorch (CPU use; the wheel on
# PyPI bundles CUDA libraries, several GB) for `hugdrl bench td3`.
# Not part of the test command: benchmarks are run by hand.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv target/py-torch
target/py-torch/bin/pip install --quiet torch==2.5.1 numpy
target/py-torch/bin/python -c "import torch; print('torch', torch.__version__, 'threads', torch.get_num_threads())"
echo "then: cargo run --release -p hugdrl -- bench td3 --python target/py-torch/bin/python --write docs/benchmarks.md"
