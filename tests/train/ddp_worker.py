"""Run by ``test_distributed.py`` under ``torch.distributed.run``: a few micro training steps,
then each rank writes the weights it holds to ``OUT/rank{R}.safetensors``.

    python -m torch.distributed.run --standalone --nproc_per_node 2 ddp_worker.py DATA OUT STAGE \
        [stop K | resume]
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from conftest import micro_model, micro_train
from mirascene.train.loop import DataSpec, train


def main() -> None:
    data, out, stage, *mode = sys.argv[1:]
    out = Path(out)
    torch.set_num_threads(1)
    cfg = micro_train(stage, "ccm", steps=3, val_samples=1)
    stop = int(mode[1]) if mode[:1] == ["stop"] else None
    resume = mode == ["resume"]
    result = train(
        cfg,
        micro_model("ccm"),
        DataSpec(data),
        out / "run",
        stop_at=stop,
        resume=resume,
        progress=False,
    )
    assert result.step == (stop or 3)
    state = {k: v.detach().contiguous() for k, v in result.model.state_dict().items()}
    save_file(state, os.fspath(out / f"rank{os.environ['RANK']}.safetensors"))


if __name__ == "__main__":
    main()
