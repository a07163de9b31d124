"""The deployable spiking models learn, with nothing but their registered training settings (issue 12).

On the paper's real CARLA frames (shared/carla_seed, 60 samples), 20 epochs of each deployable spiking
model must fit the training split and beat the always-stop rate on the held-out test splits. Before
issue 12, snn-truenorth stayed at the always-stop rate (0.667) on this data at 60 and 100 epochs.
The emulated-data cause of the collapse (neuron state carried from the first observation into the
second) is pinned by tests/test_state_reset.py; the full-size results are in examples/results/.
"""

import pytest

from dvs_sim import open_data
from toolchain.models import training_defaults
from toolchain.preprocess import data_config_for
from toolchain.train import train_model


@pytest.mark.parametrize("model_name, config", [
    ("snn-deployable", {"channels": 8, "hidden": 32, "vote_size": 4}),
    ("snn-truenorth", {"channels": 16, "vote_size": 4}),
])
def test_deployable_spiking_models_learn_the_carla_seed(tmp_path, model_name, config):
    from toolchain.checkpoint import load_checkpoint

    data = open_data("carla-seed")
    data_config = data_config_for(data, "carla-seed", model_name, downsample=4)
    own = training_defaults(model_name)
    path = train_model(model_name, data, data_config, config, epochs=20, seed=0, out_dir=tmp_path, batch_size=16,
                       lr=own["lr"], lr_schedule="cosine", progress=False, num_threads=1)
    metrics = load_checkpoint(path).metrics
    train, test = metrics["train"], metrics["test"]
    assert train["auc"] >= 0.95, train
    assert test["auc"] >= 0.9, test
    assert test["accuracy"] >= test["always_stop_accuracy"] + 0.15, test
