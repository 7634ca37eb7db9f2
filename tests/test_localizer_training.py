"""Training the localizers on a tiny simulated set: the paper's CNN (37 layers, resume,
export, int8, parity), AlexNet's shape, the edge CNN (augmentation that keeps labels exact,
export with calibrated sigmas), the paper's FFNN through trainbr to ONNX. Real torch, real
ONNX Runtime, small data."""

import json
import math

import numpy as np
import onnxruntime as ort
import pytest
import torch

from edge_tools.localization.dataset import load_geo_set
from edge.localization.regressors import EdgeCNN, PaperFFNN, WholeImageRegressor
from edge_train.localization.cnn import (
    AlexNetRegression,
    CNNTrainConfig,
    CNNTrainer,
    PaperCNN,
    ZeroCenter,
)
from edge_train.localization.edge_cnn import (
    EdgeCNNConfig,
    EdgeCNNTrainer,
    augment,
    yaw_shift,
)


def test_paper_cnn_has_37_layers_and_the_papers_shapes():
    m = PaperCNN()
    convs = [l for l in m.features if isinstance(l, torch.nn.Conv2d)]
    pools = [l for l in m.features if isinstance(l, torch.nn.MaxPool2d)]
    bns = [l for l in m.features if isinstance(l, torch.nn.BatchNorm2d)]
    relus = [l for l in m.features if isinstance(l, torch.nn.ReLU)]
    assert len(convs) == len(bns) == len(relus) == 10 and len(pools) == 4
    # the input layer (zero-centring), 10 sets of three, 4 pools; then FC 3 and the regression output
    assert isinstance(m.features[0], ZeroCenter) and len(m.features) + 2 == 37
    assert convs[0].out_channels == 24 and convs[-1].out_channels == 64
    assert convs[0].kernel_size == (5, 5) and convs[-1].kernel_size == (2, 2)
    assert [(p.kernel_size, p.stride) for p in pools] == [(3, 2), (3, 2), (2, 1), (2, 1)]
    assert m.fc.out_features == 3
    assert m(torch.zeros(2, 3, 240, 320)).shape == (2, 3)
    assert AlexNetRegression()(torch.zeros(1, 3, 227, 227)).shape == (1, 3)


def test_cnn_trains_resumes_refuses_changed_settings_and_ships(tiny_sim_dataset, tmp_path):
    from edge_train.localization.pipeline import ship_paper_cnn
    work = tmp_path / "work"
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=2, batch=4, stop_after=1)
    t = CNNTrainer(cfg)
    t.run()
    assert t.epoch == 1 and not t.finished
    assert (work / "checkpoint.pt").is_file() and (work / "curves.png").is_file()
    cfg.stop_after = 0
    t2 = CNNTrainer(cfg)                                   # resumes at epoch 1
    assert t2.epoch == 1
    t2.run()
    assert t2.finished and len(t2.history) == 2
    with pytest.raises(ValueError, match="other settings"):
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=2, batch=4, lr=1e-3))
    models = tmp_path / "models"
    models.mkdir()
    entries = ship_paper_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...", progress=lambda m: None)
    assert [e["precision"] for e in entries] == ["fp32", "int8"]
    assert entries[0]["parity"]["fp32_vs_torch_max_abs"] < 1e-3
    gs = load_geo_set(tiny_sim_dataset, "test")
    import cv2
    img = cv2.imread(str(gs.samples[0].image))
    fp32 = WholeImageRegressor(models / "cnn-tiny.fp32.onnx").estimate(img)
    int8 = WholeImageRegressor(models / "cnn-tiny.int8.onnx").estimate(img)
    assert fp32.shape == (3,) and int8.shape == (3,) and np.all(np.isfinite(int8))
    # int8 where it is meant to be: every convolution's weights int8, the last layer (degrees that
    # an 8-bit tensor would round) float. How close int8 comes to fp32 is a property of a trained
    # network, measured on the shipped models (`edge eval localization`, their manifest metrics);
    # a two-epoch network on 12 images has no accuracy to keep.
    _assert_convolutions_int8_last_layer_float(models / "cnn-tiny.int8.onnx")


def _assert_convolutions_int8_last_layer_float(path):
    import onnx
    g = onnx.load(str(path)).graph
    inits = {i.name: i for i in g.initializer}
    made_by = {o: n for n in g.node for o in n.output}
    convs = [n for n in g.node if n.op_type == "Conv"]
    assert convs
    for conv in convs:
        dq = made_by[conv.input[1]]
        assert dq.op_type == "DequantizeLinear" and inits[dq.input[0]].data_type == onnx.TensorProto.INT8
    last = [n for n in g.node if n.op_type == "Gemm"][-1]
    assert inits[last.input[1]].data_type == onnx.TensorProto.FLOAT and last.input[0] not in {
        o for n in g.node if n.op_type == "DequantizeLinear" for o in n.output}


def test_normalised_responses_give_degrees_again_in_float64():
    """The standardisation undone after the last layer: the output is the trained network's
    normalised output times the deviation plus the mean, to float64 round-off (a longitude of
    139.5 deg folded into a float32 bias would be off by metres)."""
    from edge_train.localization.cnn import WithResponseMean
    torch.manual_seed(0)
    m = PaperCNN().eval()
    x = torch.rand(2, 3, 240, 320) * 255
    mean, std = [35.7105, 139.5241, 181.0], [0.00101, 0.00127, 101.3]
    with torch.no_grad():
        want = m(x).double() * torch.tensor(std, dtype=torch.float64) + torch.tensor(mean, dtype=torch.float64)
        got = WithResponseMean(m, mean, std)(x)
    assert got.dtype == torch.float64
    assert torch.allclose(got[:, :2], want[:, :2], atol=1e-7, rtol=0)   # 1 cm
    assert torch.allclose(got[:, 2], want[:, 2], atol=1e-3, rtol=0)     # float32 weights x 101 deg


def test_cnn_with_normalised_responses_and_adam_ships_degrees_and_its_training_hashes(tiny_sim_dataset, tmp_path):
    """The documented deviation of issue 15: responses standardised by their training mean and
    deviation (and Adam), folded back at export, so the shipped graph writes degrees like the
    paper's; the manifest names the procedure and the training images' content hashes."""
    from edge_tools.leakage import FIELD, load_training_hashes
    from edge_train.localization.pipeline import ship_paper_cnn
    work = tmp_path / "work"
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=2, batch=4, lr=1e-3,
                         responses="normalised", solver="adam")
    t = CNNTrainer(cfg)
    t.run()
    assert abs(t.targets.mean(axis=0)).max() < 1e-4 and np.allclose(t.targets.std(axis=0), 1, atol=1e-3)
    with pytest.raises(ValueError, match="other settings"):                # the solver is part of the run
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=2, batch=4, lr=1e-3,
                                  responses="normalised"))
    models = tmp_path / "models"
    models.mkdir()
    entries = ship_paper_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...", progress=lambda m: None)
    training = entries[0]["training"]
    assert training["solver"] == "adam" and training["procedure"].startswith("documented deviation")
    assert "responses normalised" in training["procedure"]
    gs = load_geo_set(tiny_sim_dataset, "train")
    hashes = load_training_hashes(models / training[FIELD])
    assert len(hashes) == len(gs)
    import cv2
    for precision in ("fp32", "int8"):
        est = WholeImageRegressor(models / f"cnn-tiny.{precision}.onnx").estimate(cv2.imread(str(gs.samples[0].image)))
        # degrees on the tiny set's street (latitude 35.71, longitude 139.52), within a few
        # training deviations: the standardisation is undone inside the graph
        assert abs(est[0] - 35.71) < 0.05 and abs(est[1] - 139.523) < 0.05
    assert entries[0]["parity"]["fp32_vs_torch_max_abs"] < 1e-3          # degrees (the compass's at most)


def test_cnn_yaw_shift_augmentation_turns_only_the_compass_response(tiny_sim_dataset, tmp_path):
    """``augment="yaw-shift"``: every batch is new images with the same positions and a compass
    response turned by at most the shift's angle at the network's input width; the setting is
    part of the run (a resume with another refuses) and of the shipped procedure."""
    from edge_train.localization.pipeline import ship_paper_cnn
    work = tmp_path / "work"
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=1, batch=4, lr=1e-3,
                         responses="normalised", augment="yaw-shift")
    t = CNNTrainer(cfg)
    idx = np.arange(4)
    x, y = t.batch(idx, np.random.default_rng(3))
    x0, y0 = t.batch(idx, np.random.default_rng(4))
    assert x.shape == (4, 3, 240, 320) and not torch.equal(x, x0)          # each draw augments anew
    raw = y.numpy().astype(np.float64) * t.response_std + t.response_mean
    assert np.allclose(raw[:, :2], t.raw[idx, :2], rtol=0, atol=1e-9)     # latitude, longitude untouched
    turn = (raw[:, 2] - t.raw[idx, 2] + 180) % 360 - 180
    assert np.all(np.abs(turn) <= math.degrees(math.atan(16 / t.fx_px)) + 1e-3) and np.any(np.abs(turn) > 0.01)
    t.run()
    with pytest.raises(ValueError, match="other settings"):
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=1, batch=4, lr=1e-3,
                                  responses="normalised"))
    with pytest.raises(ValueError, match="augment must be"):
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(tmp_path / "w2"), augment="flip"))
    models = tmp_path / "models"
    models.mkdir()
    training = ship_paper_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...",
                              progress=lambda m: None)[0]["training"]
    assert training["augment"] == "yaw-shift" and "augmented (yaw-shift" in training["procedure"]


def test_a_compass_weight_scales_the_compass_share_of_the_loss_and_is_undone_at_export(tiny_sim_dataset, tmp_path):
    """``compass_weight=w``: the standardised compass response spreads sqrt(w) times as far as
    the position's (so its half-MSE share is w times), the shipped graph still writes degrees,
    and a weight without normalised responses is refused."""
    from edge_train.localization.pipeline import ship_paper_cnn
    work = tmp_path / "work"
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=1, batch=4, lr=1e-3,
                         responses="normalised", compass_weight=9.0)
    t = CNNTrainer(cfg)
    assert np.allclose(t.targets.std(axis=0), [1, 1, 3], atol=1e-3)
    t.run()
    models = tmp_path / "models"
    models.mkdir()
    entry = ship_paper_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...",
                           progress=lambda m: None)[0]
    assert entry["training"]["compass_weight"] == 9.0 and "weighted 9 times" in entry["training"]["procedure"]
    import cv2
    gs = load_geo_set(tiny_sim_dataset, "train")
    est = WholeImageRegressor(models / "cnn-tiny.fp32.onnx").estimate(cv2.imread(str(gs.samples[0].image)))
    assert abs(est[0] - 35.71) < 0.05 and abs(est[1] - 139.523) < 0.05
    with pytest.raises(ValueError, match="compass_weight needs normalised"):
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(tmp_path / "w2"), compass_weight=9.0))


def test_a_sine_and_cosine_compass_trains_and_ships_degrees(tiny_sim_dataset, tmp_path):
    """``compass="sincos"``: four outputs (latitude, longitude, sine, cosine), the augmented
    compass turned before it is encoded; the shipped graph writes (1, 3) degrees, the compass
    within 0..360, in fp32 and int8, and the shipped checkpoint loads back to the same network."""
    from edge_train.localization.cnn import load_cnn_checkpoint
    from edge_train.localization.pipeline import ship_paper_cnn
    work = tmp_path / "work"
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(work), epochs=1, batch=4, lr=1e-3,
                         responses="normalised", compass="sincos", augment="yaw-shift")
    t = CNNTrainer(cfg)
    assert t.targets.shape[1] == 4 and np.allclose(np.hypot(t.targets[:, 2], t.targets[:, 3]), 1.0, atol=1e-5)
    _, y = t.batch(np.arange(4), np.random.default_rng(0))
    assert np.allclose(np.hypot(y[:, 2].numpy(), y[:, 3].numpy()), 1.0, atol=1e-5)
    t.run()
    models = tmp_path / "models"
    models.mkdir()
    entry = ship_paper_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...",
                           progress=lambda m: None)[0]
    assert entry["training"]["compass"] == "sincos" and "sine and cosine" in entry["training"]["procedure"]
    import cv2
    gs = load_geo_set(tiny_sim_dataset, "train")
    for precision in ("fp32", "int8"):
        est = WholeImageRegressor(models / f"cnn-tiny.{precision}.onnx").estimate(cv2.imread(str(gs.samples[0].image)))
        assert abs(est[0] - 35.71) < 0.05 and abs(est[1] - 139.523) < 0.05 and 0.0 <= est[2] < 360.0
    shipped, _ = load_cnn_checkpoint(models / entry["training"]["checkpoint"])
    trained, _ = load_cnn_checkpoint(work / "checkpoint.pt")
    x = torch.rand(1, 3, 240, 320) * 255
    with torch.no_grad():
        assert torch.allclose(shipped(x), trained(x), atol=1e-6)
    with pytest.raises(ValueError, match="sincos needs normalised"):
        CNNTrainer(CNNTrainConfig(data=str(tiny_sim_dataset), work=str(tmp_path / "w2"), compass="sincos"))


def test_a_diverging_cnn_run_is_a_one_line_error(tiny_sim_dataset, tmp_path):
    cfg = CNNTrainConfig(data=str(tiny_sim_dataset), work=str(tmp_path), epochs=1, batch=4, lr=1e6)
    with pytest.raises(ValueError, match="diverged"):
        CNNTrainer(cfg).run()


@pytest.mark.parametrize("dx", [-12.0, 0.0, 9.0])
def test_yaw_shift_keeps_world_bearings(dx):
    """A vertical stripe keeps its world bearing after the shift: its bearing in the image plus
    the new heading label is the same world direction."""
    fx = 114.25
    img = np.full((120, 160, 3), 90, np.uint8)
    img[:, 100:102] = 255
    out, heading = yaw_shift(img, 40.0, dx, 0.0, fx)
    col = float(np.argmax(out[60, :, 0].astype(int)))
    before = 40.0 + math.degrees(math.atan2(100.5 - 80.0, fx))
    after = heading + math.degrees(math.atan2(col + 0.5 - 80.0, fx))
    assert after == pytest.approx(before, abs=0.8)


def test_augment_keeps_shape_and_a_heading():
    img = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    out, heading = augment(img, 350.0, np.random.default_rng(2), 114.25)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert 0 <= heading < 360 and abs((heading - 350 + 180) % 360 - 180) <= math.degrees(math.atan(16 / 114.25)) + 1e-9


def test_edge_cnn_trains_and_ships_with_calibrated_sigmas(tiny_sim_dataset, tmp_path):
    from edge_train.localization.pipeline import ship_edge_cnn
    work = tmp_path / "edge"
    t = EdgeCNNTrainer(EdgeCNNConfig(data=str(tiny_sim_dataset), work=str(work), epochs=1, batch=4,
                                     val_fraction=0.3))
    t.run()
    assert (work / "best.pt").is_file()
    models = tmp_path / "models"
    models.mkdir()
    entries = ship_edge_cnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...", progress=lambda m: None)
    for e in entries:
        assert e["calibration"]["position_factor"] > 0 and e["calibration"]["heading_factor"] > 0
        assert e["parity"]["fp32_vs_torch_max_abs"] < 1e-2
    import cv2
    gs = load_geo_set(tiny_sim_dataset, "test")
    est = EdgeCNN(models / "edge-cnn-tiny.int8.onnx").estimate(cv2.imread(str(gs.samples[0].image)))
    assert est["sigma_m"] > 0 and est["sigma_heading_deg"] > 0 and 0 <= est["heading_deg"] < 360


def test_paper_ffnn_trainbr_to_onnx(tiny_sim_dataset, tmp_path):
    from edge_train.localization.paper_ffnn import (
        labelled_inputs,
        load_paper_ffnn,
        train_paper_ffnn,
    )
    from edge_train.localization.pipeline import ship_paper_ffnn
    work = tmp_path / "ffnn"
    summary = train_paper_ffnn(tiny_sim_dataset, work, epochs=5, progress=lambda m: None)
    assert 0 < summary["gamma"] <= summary["n_params"] == 72 * 48 + 48 + 48 * 3 + 3
    assert json.loads((work / "summary.json").read_text())["epochs_requested"] == 5
    models = tmp_path / "models"
    models.mkdir()
    ship_paper_ffnn(work, tiny_sim_dataset, models, "tiny", "edge train localizer ...", progress=lambda m: None)
    gs = load_geo_set(tiny_sim_dataset, "train")
    x = labelled_inputs(gs.samples, len(gs.classes))
    net, xs, ts = load_paper_ffnn(work / "ffnn.npz")
    want = ts.reverse(net.forward(xs.apply(x)))
    got = PaperFFNN(models / "ffnn-tiny.fp32.onnx").estimate(x.astype(np.float32))
    want[:, 2] %= 360.0
    assert np.allclose(got[:, :2], want[:, :2], atol=1e-4)
    assert np.allclose(got[:, 2], want[:, 2], atol=1e-2)
    sess = ort.InferenceSession(str(models / "ffnn-tiny.int8.onnx"), providers=["CPUExecutionProvider"])
    assert sess.run(None, {"boxes": x[:2].astype(np.float32)})[0].shape == (2, 3)


def test_validation_is_a_band_of_the_name_hash_disjoint_from_the_test_split():
    from pathlib import Path
    from types import SimpleNamespace

    from edge_tools.detection.datasets import hash_split
    from edge_train.localization.edge_cnn import name_hash, split_train_val
    names = [f"img{i:04d}.jpg" for i in range(2000)]
    everything = [SimpleNamespace(image=Path(n)) for n in names]
    tr, va = split_train_val(everything, 0.1)                       # a set with its own splits
    assert 150 < len(va) < 250 and all(name_hash(s.image.name) < 0.1 for s in va)
    hashed_train = [s for s in everything if hash_split(s.image.name) == "train"]   # no splits/: hash >= 0.2
    tr, va = split_train_val(hashed_train, 0.1)
    assert 100 < len(va) < 300
    assert all(hash_split(s.image.name) == "train" for s in va)     # never a test image
    assert len(tr) + len(va) == len(hashed_train)
