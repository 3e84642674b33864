"""Robot models composed into task scenes (loaded from MuJoCo Menagerie)."""

from .panda import PANDA, PandaDescription, load_panda_spec, make_panda_ik_model, prepare_panda_spec

__all__ = ["PANDA", "PandaDescription", "load_panda_spec", "make_panda_ik_model", "prepare_panda_spec"]
