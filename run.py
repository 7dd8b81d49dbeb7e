"""blendforge: python run.py [source.path=DIR target.path=DIR output_dir=DIR backend=NAME ...]"""
import sys

import hydra
from omegaconf import DictConfig

from framework.pipeline import check_overrides, cli_job, latent_parts_mean_latent
from framework.registry import load_plugins

load_plugins()  # registers every plugin's config before Hydra composes


@hydra.main(version_base="1.3", config_path="configs", config_name="config")
def main(cfg: DictConfig):
    return cli_job(cfg)  # an input error: one line on stderr, exit status 2


if __name__ == "__main__":
    sys.argv[1:] = latent_parts_mean_latent(sys.argv[1:])  # extractor=vae converter=mlp: the seed's pipeline
    check_overrides(sys.argv[1:])  # a misspelt backend or setting: one line, exit status 2
    main()
