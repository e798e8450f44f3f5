"""The FTGN model (FTGN_SPEC §2): config, model, its output, builder and parameter count."""

from ftgn.modeling.model.ftgn import FTGN, build_model, count_parameters
from ftgn.modeling.model.model_config import TABLE1_ROWS, ModelConfig
from ftgn.modeling.model.output import ModelOutput

__all__ = ["FTGN", "TABLE1_ROWS", "ModelConfig", "ModelOutput", "build_model", "count_parameters"]
