"""The ladder from `small` (the paper's recipe on the CPU-sized grid) to `demo`: one config a rung, each
naming the rung below as its base, the top one `demo` itself."""
import json

from voxelnet_keras.config import CONFIG_DIR, load_config

LADDER = sorted((CONFIG_DIR / "ladder").glob("*.json"))


def without_names(config):
    """A config without its name, description and default score threshold (each rung's comes from val)."""
    config = {k: v for k, v in config.items() if k not in ("name", "description")}
    return {**config, "inference": {k: v for k, v in config["inference"].items() if k != "score_threshold"}}


def test_each_rung_names_the_one_below_and_the_top_is_demo():
    assert [p.stem.split("_")[0] for p in LADDER] == [str(k) for k in range(len(LADDER))] and len(LADDER) >= 6
    bases = [json.loads(p.read_text())["base"] for p in LADDER]
    assert bases == ["small"] + [f"ladder/{p.stem}" for p in LADDER[:-1]]
    assert without_names(load_config(str(LADDER[-1]))) == without_names(load_config("demo"))


def test_each_rung_changes_something_and_the_first_trains_as_long_as_demo():
    configs = [without_names(load_config(str(p))) for p in LADDER]
    assert all(a != b for a, b in zip(configs, configs[1:]))
    first, demo = configs[0], load_config("demo")
    assert first["train"]["optimizer"] == "sgd" and first["loss"]["classification"] == "eq_1_8"
    assert first["anchor"]["extra_sizes"] == [] and first["augment"]["flip_probability"] == 0
    # every frame of the training split seen as often, the rate dropped at the same epoch
    assert (first["train"]["epochs"], first["train"]["lr_drop_epoch"]) == (demo["train"]["epochs"],
                                                                          demo["train"]["lr_drop_epoch"])
