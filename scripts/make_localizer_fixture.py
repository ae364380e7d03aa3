"""Build tests/data/localizer_learned_val.npz: 24 VAL frames, their pairs and MiniLM text embeddings.

Run after `vista-mani data localizer` (which writes runs/localizer_data/val.npz); the shipped-weights
test in tests/test_learned_localizer.py scores the weights on these frames.
"""

from pathlib import Path

import numpy as np

from vista_mani.offline import localizer_data as ld
from vista_mani.offline.localizer_train import text_embeddings


def main() -> None:
    d = ld.load_data("runs/localizer_data/val.npz")
    rng = np.random.default_rng(0)
    frames = np.sort(rng.choice(len(d["rgb"]), 24, replace=False))
    sub = ld.subset_frames(d, frames)
    used = np.unique(sub["pair_text"])
    emb = text_embeddings(d["texts"].tolist(), Path("runs/localizer_train"))[used]
    remap = np.full(len(d["texts"]), -1)
    remap[used] = np.arange(len(used))
    sub["pair_text"] = remap[sub["pair_text"]].astype(np.int32)
    sub["texts"] = d["texts"][used]
    sub["text_emb"] = emb.astype(np.float16).astype(np.float32)
    out = Path("tests/data/localizer_learned_val.npz")
    out.parent.mkdir(exist_ok=True)
    np.savez_compressed(out, **sub)
    print(out, out.stat().st_size, ld.counts(sub))


if __name__ == "__main__":
    main()
