"""Helpers shared by verb modules."""

from __future__ import annotations

import argparse

from huskyloc.config import Config, load_config

__all__ = ["config_from_args"]


def config_from_args(args: argparse.Namespace) -> Config:
    """The config named by ``--config``/``--set`` (raises ConfigError, exit 2)."""
    return load_config(args.config, args.overrides)
