"""Held-out IoU by target family of two grammar fits' target autoencoders on the same held-out samples (the first
fit's held-out split): did refitting on more families keep the IoU on the families both were trained on? JSON out.

    python benchmarks/scripts/probes/iou_by_family.py outputs/reproduce_everyday/grammar outputs/reproduce_default/grammar
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

from adaptgrasp.grammar.autoencoders import AutoencoderConfig, VoxelAutoencoder
from adaptgrasp.grammar.dataset import load_split
from adaptgrasp.grammar.encoder import target_side
from adaptgrasp.grammar.train import _held_out_ious

torch.set_num_threads(1)
fits = [Path(p) for p in sys.argv[1:3]]
held = load_split(fits[0] / "data", "held_out_objects")
sides = np.stack([target_side(m) for m in held["mass"]])
families = np.array([str(i).split("/", 1)[0] for i in held["object_id"]])
result = {"held_out_samples_of": str(fits[0]), "samples_per_family": {f: int((families == f).sum())
                                                                   for f in dict.fromkeys(families)}}
for fit in fits:
    config = json.loads((fit / "fit_config.json").read_text())
    trained_on = set(config["data"].get("families") or [])
    per = {}
    for mode in config["input_modes"]:
        for latent in config["target_latents"]:
            name = f"target_{mode}_{latent}"
            model = VoxelAutoencoder(AutoencoderConfig(latent_dim=latent, resolution=config["data"]["grid"]["resolution"],
                                                       side_dim=1, width=config["width"]))
            model.load_state_dict(torch.load(fit / "checkpoints" / f"{name}.done.pt", weights_only=False)["model"])
            source = "perceived" if mode == "perceived" else "full"
            scores = _held_out_ious(model, held[source], held["full"], sides).numpy()
            per[name] = {f: round(float(scores[families == f].mean()), 4) for f in dict.fromkeys(families)}
    result[str(fit)] = {"families_in_fit_config": sorted(trained_on) or "the task's default", "iou_by_family": per}
print(json.dumps(result, indent=1))
