"""A saved model folder's weights file is the same bytes whichever process wrote it, so its sha256 names its weights."""
import hashlib
import json
import subprocess
import sys

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save

from hinflow.runlog import canonical_safetensors

SAVE = """
import sys, torch
from hinflow.runlog import save_model_folder
save_model_folder(sys.argv[1], {"format": "hinflow-test", "version": 1},
                  {"head.weight": torch.arange(6.0).reshape(2, 3), "a": torch.ones(4, dtype=torch.float16)}, "model")
"""


def test_the_same_weights_saved_by_separate_processes_are_the_same_bytes(tmp_path):
    # safetensors orders its metadata by a per-process hash: without canonical headers, four saves agree by chance
    # one time in eight
    digests = set()
    for i in range(4):
        subprocess.run([sys.executable, "-c", SAVE, str(tmp_path / f"m{i}")], check=True)
        digests.add(hashlib.sha256((tmp_path / f"m{i}" / "model.safetensors").read_bytes()).hexdigest())
    assert len(digests) == 1
    path = str(tmp_path / "m0" / "model.safetensors")
    assert torch.equal(load_file(path)["head.weight"], torch.arange(6.0).reshape(2, 3))
    with safe_open(path, "pt") as f:
        assert f.metadata() == {"format": "hinflow-test", "version": "1"}


def test_a_canonical_header_sorts_the_keys_and_keeps_the_length():
    data = save({"b": torch.zeros(3), "a": torch.ones(2)}, metadata={"z": "1", "format": "x"})
    out = canonical_safetensors(data)
    n = int.from_bytes(out[:8], "little")
    assert len(out) == len(data) and out[:8] == data[:8] and out[8 + n:] == data[8 + n:]
    header = json.loads(out[8:8 + n])
    assert list(header) == ["__metadata__", "a", "b"] and list(header["__metadata__"]) == ["format", "z"]
    assert canonical_safetensors(out) == out
