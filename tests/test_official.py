"""``ftgn import-official``: official FTGN weights, mapped by name, give the same model.

The official naming is the frozen key list of tests/data/official/forecasting_tgn_keys.json
(listed from the official module tree). The files converted here are written as the official
trainer writes them (``{"epoch", "state_dict", "optimizer", "scheduler"}``, keys with DDP's
``module.`` prefix), from an ftgn model renamed by the documented inverse mapping.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
import torch
from scene_factory import make_sample
from typer.testing import CliRunner, Result

from ftgn.cli.ftgn import app
from ftgn.modeling.checkpoints import load_checkpoint, model_from_checkpoint
from ftgn.modeling.collate import collate
from ftgn.modeling.init_from import file_sha256
from ftgn.modeling.model import FTGN, ModelConfig, build_model
from ftgn.modeling.official import ftgn_name, official_name, official_payload

OFFICIAL = json.loads(
    (Path(__file__).parent / "data" / "official" / "forecasting_tgn_keys.json").read_text()
)


def _model(config: ModelConfig, seed: int = 5) -> FTGN:
    torch.manual_seed(seed)
    model = build_model(config)
    with torch.no_grad():  # every tensor distinct, so a swapped pair of names would show
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.05)
    return model


def _official_file(path: Path, model: FTGN, *, prefix: bool = True, **edit: Any) -> Path:
    """``model`` saved as the official trainer saves a DDP model (optimizer and scheduler
    included); ``drop``/``add`` remove or add one key."""
    state = official_payload(model.state_dict(), module_prefix=prefix)
    if "drop" in edit:
        del state[edit["drop"]]
    if "add" in edit:
        state[edit["add"]] = torch.zeros(3)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    scheduler = torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=[10, 20], gamma=0.15)
    torch.save({"epoch": 4, "state_dict": state, "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict()}, path)  # fmt: skip
    return path


def _invoke(*args: str) -> Result:
    return CliRunner().invoke(app, list(args))


def _one_error(result: Result) -> str:
    assert result.exit_code == 1, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in result.output, result.output
    return errors[0]


@pytest.fixture(scope="module")
def batch() -> Any:
    rng = np.random.default_rng(2)
    samples = [make_sample(rng, num_agents=a, num_lanes=n, scene_id=f"o{i}")
               for i, (a, n) in enumerate([(3, 4), (1, 2), (4, 5)])]  # fmt: skip
    return collate(samples, ModelConfig())


def test_the_mapping_covers_the_official_model_exactly() -> None:
    """ftgn's row 7 under the inverse mapping is the official model: the same 164 keys with the
    same shapes (1,859,587 parameters), and each name maps back."""
    ours = build_model(ModelConfig()).state_dict()
    renamed = {official_name(k): list(v.shape) for k, v in ours.items()}
    assert renamed == OFFICIAL["keys"]
    assert len(renamed) == OFFICIAL["tensors"] == 164
    assert sum(int(np.prod(s)) for s in renamed.values()) == OFFICIAL["parameters"]
    # Each key has an official name (renamed equals the official keys, above).
    assert all(
        ftgn_name(cast(str, official)) == k for official, k in zip(renamed, ours, strict=True)
    )


@pytest.mark.parametrize(
    ("official", "ours"),
    [
        ("vectornet.sub_graph.layers.0.layer_norm.weight", "vectornet.subgraph.layers.0.norm.weight"),
        ("vectornet.global_graph.global_graph2.key.bias", "vectornet.global_graph.heads.1.key.bias"),
        ("temporal_graph.global_graph.query.weight", "temporal.attn.heads.0.query.weight"),
        ("time_fuser.agent_layer.fc.weight", "temporal.time_fuser.out.weight"),
        ("time_fuser.time_encoder.w.bias", "temporal.time_encode.linear.bias"),
        ("sequential_encoder.weight_ih", "temporal.seq_gru.weight_ih"),
        ("sequential_memory_encoder.bias_hh", "temporal.scene_gru.bias_hh"),
        ("graph_memory_encoder.layers_2.2.weight", "memory.layers.2.norm.weight"),
        ("graph_memory_encoder.layers.1.value.bias", "memory.layers.1.attn.value.bias"),
        ("agent_feature_enhancer.agent_map_cross_attention.key.weight", "context.lane_attn.key.weight"),
        ("prediction_heads.endpoint_proposer_map.fc.bias", "head.map_proposer.out.bias"),
        ("prediction_heads.traj_regressor.mlp.layer_norm.bias", "head.completion.mlp.norm.bias"),
        ("prediction_heads.endpoint_proposal_decoder.layers.2.linear.weight", "head.point_feature.point_layers.2.linear.weight"),
        ("vectornet.global_graph.global_graph3.key.bias", None),
        ("decoder.fc.weight", None),
    ],
)  # fmt: skip
def test_documented_names(official: str, ours: str | None) -> None:
    assert ftgn_name(official) == ours


@pytest.mark.slow
def test_import_gives_the_same_model(batch: Any, tmp_path: Path) -> None:
    """Official file (DDP-prefixed keys) -> import-official -> a checkpoint that loads strictly
    and predicts exactly what the model it came from predicts."""
    source = _model(ModelConfig()).eval()
    src = _official_file(tmp_path / "epoch4.pt", source)
    out = tmp_path / "imported.pt"
    result = _invoke("import-official", str(src), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "164 tensors (1,859,587 parameters)" in result.output
    ckpt = load_checkpoint(out)
    assert ckpt["source"]["sha256"] == file_sha256(src) and ckpt["source"]["epoch"] == 4
    assert ckpt["source"]["module_prefix"] is True
    model = model_from_checkpoint(ckpt).eval()  # strict load_state_dict
    with torch.no_grad():
        want, got = source(batch), model(batch)
    for name in ("trajectories", "logits", "probabilities", "goals", "proposals"):
        assert torch.equal(getattr(want, name), getattr(got, name)), name


@pytest.mark.parametrize("kind", ["bare state dict", "unwrapped"])
def test_other_official_layouts_convert(kind: str, tmp_path: Path) -> None:
    """A bare state dict (the pretrained VectorNet's layout) and a training checkpoint saved
    without the DDP prefix: the same tensors under ftgn's names."""
    source = _model(ModelConfig(), seed=9)
    src = tmp_path / "state.pt"
    if kind == "bare state dict":
        torch.save(official_payload(source.state_dict(), module_prefix=False), src)
    else:
        _official_file(src, source, prefix=False)
    out = tmp_path / "imported.pt"
    assert _invoke("import-official", str(src), "--out", str(out)).exit_code == 0
    ckpt = load_checkpoint(out)
    assert ckpt["source"]["module_prefix"] is False
    assert all(torch.equal(ckpt["model"][k], v) for k, v in source.state_dict().items())


def test_an_ftgn_checkpoint_is_not_imported(tmp_path: Path) -> None:
    src = _official_file(tmp_path / "e.pt", _model(ModelConfig()))
    once = tmp_path / "once.pt"
    assert _invoke("import-official", str(src), "--out", str(once)).exit_code == 0
    line = _one_error(_invoke("import-official", str(once), "--out", str(tmp_path / "x.pt")))
    assert "an ftgn checkpoint already" in line


def test_a_missing_key_is_refused_by_name(tmp_path: Path) -> None:
    gone = "module.prediction_heads.refiner.fc.bias"
    src = _official_file(tmp_path / "e.pt", _model(ModelConfig()), drop=gone)
    line = _one_error(_invoke("import-official", str(src), "--out", str(tmp_path / "o.pt")))
    assert "1 tensor(s) of the model missing: prediction_heads.refiner.fc.bias" in line
    assert not (tmp_path / "o.pt").exists()


def test_an_extra_key_is_refused_by_name(tmp_path: Path) -> None:
    src = _official_file(tmp_path / "e.pt", _model(ModelConfig()),
                         add="module.prediction_heads.extra_head.fc.weight")  # fmt: skip
    line = _one_error(_invoke("import-official", str(src), "--out", str(tmp_path / "o.pt")))
    assert "1 key(s) that match no tensor of ftgn's model: prediction_heads.extra_head" in line
    assert "missing" not in line


def test_another_width_is_refused_with_the_shapes(tmp_path: Path) -> None:
    src = _official_file(tmp_path / "e.pt", _model(ModelConfig(hidden=64)))
    line = _one_error(_invoke("import-official", str(src), "--out", str(tmp_path / "o.pt")))
    assert "vectornet.sub_graph.layers.0.linear.weight (32, 128) (ftgn (64, 128))" in line
    cfg = tmp_path / "h64.json"
    cfg.write_text(json.dumps({"model": {"hidden": 64}}))
    ok = _invoke("import-official", str(src), "--out", str(tmp_path / "o.pt"), "--config", str(cfg))
    assert ok.exit_code == 0, ok.output


def test_an_existing_out_is_kept_unless_overwrite(tmp_path: Path) -> None:
    src = _official_file(tmp_path / "e.pt", _model(ModelConfig()))
    out = tmp_path / "o.pt"
    out.write_bytes(b"keep me")
    refused = _invoke("import-official", str(src), "--out", str(out))
    assert refused.exit_code == 2 and out.read_bytes() == b"keep me", refused.output
    assert _invoke("import-official", str(src), "--out", str(out), "--overwrite").exit_code == 0
    assert load_checkpoint(out)["model_config"]["tg"] is True
