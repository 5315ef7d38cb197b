"""Block types: the contract (:mod:`.base`) and one module per family."""

from .base import REQUIRED, Block, LinearModel, Param, block_types, get_block_type, register

__all__ = ["Block", "LinearModel", "Param", "REQUIRED", "block_types", "get_block_type",
           "register"]
