"""The paper's network: torchvision backbones with a 3-output tanh head, optional local weights."""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
torchvision = pytest.importorskip("torchvision")

from huskyloc.errors import InputError  # noqa: E402
from huskyloc.model_meta import ARCHITECTURES  # noqa: E402
from huskyloc.train.models import build_model, head_prefix  # noqa: E402


@pytest.mark.parametrize(("arch", "kwargs"), [("resnet18", {}), ("mobilenet_v2", {"width_mult": 0.35})])
def test_head_gives_three_outputs_in_the_open_unit_interval(arch: str, kwargs: dict[str, float]) -> None:
    model = build_model(arch, **kwargs).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 3, 64, 64) * 50)              # large inputs: tanh must still bound them
    assert out.shape == (2, 3) and bool((out.abs() <= 1).all())


@pytest.mark.parametrize("arch", ARCHITECTURES)
def test_every_architecture_ends_in_a_three_output_linear_layer(arch: str) -> None:
    with torch.device("meta"):  # shapes only: no memory or time for the weights of the big ones
        model = build_model(arch).eval()
        out = model(torch.empty(2, 3, 64, 64))
    assert out.shape == (2, 3)
    weights = model.backbone.state_dict()
    assert weights[head_prefix(arch) + "weight"].shape[0] == 3 and weights[head_prefix(arch) + "bias"].shape == (3,)


def test_local_imagenet_checkpoint_loads_all_but_the_classifier(tmp_path: Path) -> None:
    torch.manual_seed(1)
    imagenet = torchvision.models.resnet18(weights=None)          # 1000 classes, like the real file
    torch.save(imagenet.state_dict(), tmp_path / "resnet18.pth")
    model = build_model("resnet18", weights_path=str(tmp_path / "resnet18.pth"))
    own = model.backbone.state_dict()
    for key, value in imagenet.state_dict().items():
        if not key.startswith("fc."):
            assert torch.equal(own[key], value), key
    assert own["fc.weight"].shape == (3, 512)


def test_wrong_or_missing_checkpoint_is_bad_input(tmp_path: Path) -> None:
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), tmp_path / "r18.pth")
    with pytest.raises(InputError, match=r"shapes do not match resnet50|not a resnet50"):
        build_model("resnet50", weights_path=str(tmp_path / "r18.pth"))
    with pytest.raises(InputError, match="no such file"):
        build_model("resnet18", weights_path=str(tmp_path / "none.pth"))
    (tmp_path / "junk.pth").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a torch checkpoint"):
        build_model("resnet18", weights_path=str(tmp_path / "junk.pth"))
