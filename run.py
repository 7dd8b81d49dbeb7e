"""blendforge: python run.py [source.path=DIR target.path=DIR output_dir=DIR backend=NAME ...]"""
import sys

import hydra
from omegaconf import DictConfig

from framework.pipeline import latent_parts_mean_latent, output_dir_for_job, run
from framework.registry import load_plugins

load_plugins()  # registers every plugin's config before Hydra composes


@hydra.main(version_base="1.3", config_path="configs", config_name="config")
def main(cfg: DictConfig):
    cfg.output_dir = output_dir_for_job(cfg)
    return run(cfg)


if __name__ == "__main__":
    sys.argv[1:] = latent_parts_mean_latent(sys.argv[1:])  # extractor=vae converter=mlp: the seed's pipeline
    main()
