import dataclasses
from pathlib import Path

import pytest

from smartpack.orders import ShelfConfig
from smartpack.station import PickerConfig, StationConfig, load_config, loads_config

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TOML = StationConfig().to_toml()


def test_shipped_station_toml_is_the_default_station():
    assert load_config(REPO / "station.toml") == StationConfig()


def test_round_trip(tmp_path):
    cfg = dataclasses.replace(StationConfig(), picker=dataclasses.replace(StationConfig().picker, z_picker_m=0.95))
    cfg.save(tmp_path / "s.toml")
    assert load_config(tmp_path / "s.toml") == cfg
    (tmp_path / "bom.toml").write_text(cfg.to_toml(), encoding="utf-8-sig")
    assert load_config(tmp_path / "bom.toml") == cfg


def test_defaults_match_the_paper_and_architecture():
    cfg = StationConfig()
    assert cfg.picker.z_picker_m == 1.0 and cfg.picker.d_obj_m == 0.3
    assert cfg.container.inner_size_m == (0.6, 0.4, 0.3)
    intr = cfg.picker_camera.intrinsics
    assert (intr.width, intr.height) == (1280, 720)
    assert (intr.ppx, intr.ppy) != (640, 360)  # real D435 principal points are off-centre


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("z_picker_m = 1.0\n", "", "missing key picker.z_picker_m"),
        ("[container]\n", "[box]\n", "missing key container"),
        ("z_picker_m = 1.0", 'z_picker_m = "one"', "picker.z_picker_m must be a number"),
        ("width = 1280", "width = 1280.5", r"picker_camera.intrinsics.width must be an integer"),
        ("serial = \"\"", "serial = 12", "picker_camera.serial must be a string"),
        ("d_obj_m = 0.3", "d_obj_m = -0.3", "picker.d_obj_m must be positive"),
        ("d_obj_m = 0.3", "d_obj_m = 0.3\nextra = 1", "unknown key picker.extra"),
        ("[planning]", "[planning]\nspeed = 1", "unknown key planning.speed"),
        ("margin_m = 0.005", "margin_m = -0.001", "planning.margin_m must be >= 0"),
        ("resolution_m = 0.002", "resolution_m = 0.01", "planning.resolution_m must be 0.001-0.005"),
        ("z_picker_m = 1.0", "z_picker_m = true", "picker.z_picker_m must be a number"),
        ("[picker]", "[picker", "not valid TOML"),
        ("goods_m = []", "goods_m = [[0.07, 0.07]]", r"planning.goods_m\[0\] must be \[w, h, d\] or \[w, h, d, freq"),
        ("goods_m = []", "goods_m = [[0.07, 0.0, 0.2]]", r"planning.goods_m\[0\] must be .*positive"),
        ("goods_m = []", "goods_m = [[0.07, nan, 0.2]]", r"planning.goods_m\[0\] must be .*positive"),
        ("goods_m = []", "goods_m = [[0.07, 0.07, 0.2, 0]]", r"planning.goods_m\[0\] must be .*positive"),
        ("order_m = []", "order_m = [[0.07, 0.07, 0.2, 1]]", r"planning.order_m\[0\] must be \[w, h, d\], positive"),
        ("order_m = []", "order_m = [[0.1, 0.1, 0.1], [1.0, 1.0, 1.0]]",
         r"planning.order_m\[1\] \(1000 x 1000 x 1000 mm\) does not fit the container \(600 x 400 x 300 mm\)"),
        ("order_m = []", "order_m = [[0.595, 0.1, 0.1]]", r"planning.order_m\[0\] .* with planning.margin_m on every"),
        ("rollouts = 8", "rollouts = -1", r"planning.rollouts must be 0-1000"),
        ("rollouts = 8", "rollouts = 1.5", r"planning.rollouts must be an integer"),
        ("goods_m = []", "goods_m = 0.07", "planning.goods_m must be an array"),
        # Values that loaded before and then crashed, hung or exhausted memory (tracebacks, an
        # endless record loop, the OOM killer at 24 GB).
        ("margin_m = 0.005", "margin_m = inf", "planning.margin_m must be finite"),
        ("z_picker_m = 1.0", "z_picker_m = inf", "picker.z_picker_m must be finite"),
        ("k1 = 1000.0", "k1 = inf", "planning.k1 must be finite"),
        ("depth_scale_m = 0.001", "depth_scale_m = inf", "picker_camera.depth_scale_m must be finite"),
        ("fx = 642.5999755859375", "fx = inf", "picker_camera.intrinsics.fx must be finite"),
        ("ppx = 637.4000244140625", "ppx = nan", "picker_camera.intrinsics.ppx must be finite"),
        ("ppx = 637.4000244140625", "ppx = -1e9", r"picker_camera.intrinsics principal point .* outside"),
        ("width = 1280", "width = 100000", r"picker_camera.intrinsics is 100000 x 720 px, at most 4096"),
        ("inner_size_m = [\n    0.6,", "inner_size_m = [\n    100.0,", "container.inner_size_m must be at most 2 m"),
        ("edge_bias_px = 0.5", "edge_bias_px = nan", "picker.edge_bias_px must be finite"),
        ("edge_bias_px = 0.5", "edge_bias_px = -100.0", "picker.edge_bias_px must be -1 to 3"),
        ("de_runs = 3", "de_runs = 1000000000", "planning.de_runs must be at most 100"),
        ("a_min_m2 = 0.0004", "a_min_m2 = 1000000.0",
         r"picker.a_min_m2 must be below the container floor, 0.6 x 0.4 m = 0.24 m\^2: no item that fits"),
        ('planner = "smart"', 'planner = "foo"', "planning.planner: unknown planner 'foo'"),
    ],
)
def test_bad_config_names_the_key(old, new, match):
    assert old in DEFAULT_TOML
    with pytest.raises(ValueError, match=match):
        loads_config(DEFAULT_TOML.replace(old, new, 1))


def test_a_min_is_below_what_the_picker_camera_can_see():
    """With the picker 0.32 m from the lens the camera sees 0.2285 m2 there, less than the 0.24 m2 floor."""
    picker = PickerConfig(z_picker_m=0.32, d_obj_m=0.3, a_min_m2=0.23)
    with pytest.raises(ValueError, match=r"picker.a_min_m2 must be below the picker camera's view at "
                                         r"picker.z_picker_m, 0.2285 m\^2: no object could be measured; got 0.23"):
        StationConfig(picker=picker)
    StationConfig(picker=dataclasses.replace(picker, a_min_m2=0.22))  # a station is free to set it that high


def test_a_file_written_before_an_added_key_loads_with_its_default():
    """Recordings keep the station.toml of their day: keys added later may be missing."""
    old = DEFAULT_TOML.replace("goods_m = []\n", "").replace('de_constraint = "lampinen"\n', "")
    old = old.replace("order_m = []\n", "").replace("rollouts = 8\n", "")
    assert old.count("\n") == DEFAULT_TOML.count("\n") - 4
    assert loads_config(old) == StationConfig()
    told = DEFAULT_TOML.replace("goods_m = []", "goods_m = [[0.071, 0.071, 0.235], [0.3, 0.22, 0.06]]")
    goods = loads_config(told.replace("[0.3, 0.22, 0.06]", "[0.22, 0.3, 0.06]")).planning.goods()
    # w is the longer footprint side, as in measured items.
    assert [(g.w_m, g.h_m, g.d_m) for g in goods] == [(0.071, 0.071, 0.235), (0.3, 0.22, 0.06)]
    assert loads_config(told).planning.knowledge().weights == (1.0, 1.0)  # three numbers a good: equally often


def test_the_station_knows_the_order_or_the_goods_with_their_frequencies():
    told = DEFAULT_TOML.replace("goods_m = []", "goods_m = [[0.071, 0.071, 0.235, 3], [0.3, 0.22, 0.06]]")
    k = loads_config(told).planning.knowledge()
    assert k.kind == "assortment" and k.weights == (3.0, 1.0)
    assert [(g.w_m, g.h_m, g.d_m) for g in k.goods] == [(0.071, 0.071, 0.235), (0.3, 0.22, 0.06)]
    order = loads_config(told.replace("order_m = []", "order_m = [[0.2, 0.3, 0.05], [0.1, 0.1, 0.1]]")).planning
    k = order.knowledge()
    assert k.kind == "order" and [(g.w_m, g.h_m, g.d_m) for g in k.goods] == [(0.3, 0.2, 0.05), (0.1, 0.1, 0.1)]
    assert not StationConfig().planning.knowledge() and StationConfig().planning.rollouts == 8


def test_bad_transform_is_refused():
    text = DEFAULT_TOML.replace("-1.0,\n        0.0,\n        0.2,", "1.0,\n        0.0,\n        0.2,", 1)
    assert text != DEFAULT_TOML
    with pytest.raises(ValueError, match="T_container_camera.*rotation"):
        loads_config(text)


def test_missing_file(tmp_path):
    with pytest.raises(ValueError, match="no such configuration file"):
        load_config(tmp_path / "nope.toml")


def test_assortment_command_sets_goods_m_and_keeps_a_backup(tmp_path, capsys):
    from smartpack.cli import main

    items = tmp_path / "order.csv"
    items.write_text("seq,name,w_mm,h_mm,d_mm\n1,milk,71,71,235\n1,tray,195,270,60\n2,milk again,71,71,235\n")
    cfg = tmp_path / "station.toml"
    StationConfig().save(cfg)
    assert main(["assortment", str(items), "--config", str(cfg), "--write"]) == 0
    out = capsys.readouterr()
    assert "2 goods" in out.out and "previous file kept" in out.err
    goods = load_config(cfg).planning.goods()
    assert [(g.w_m, g.h_m, g.d_m) for g in goods] == [(0.071, 0.071, 0.235), (0.27, 0.195, 0.06)]
    backups = list(tmp_path.glob("station.toml.bak-*"))
    assert len(backups) == 1 and load_config(backups[0]) == StationConfig()
    # Bad input: one line, exit 2, nothing written.
    before = cfg.read_text()
    items.write_text("seq,name,w_mm,h_mm,d_mm\n1,huge,900,71,235\n")
    assert main(["assortment", str(items), "--config", str(cfg), "--write"]) == 2
    assert "larger than the container" in capsys.readouterr().err and cfg.read_text() == before
    assert main(["assortment", str(items), "--write"]) == 2
    assert "--write needs --config" in capsys.readouterr().err


def test_a_recorded_sessions_station_toml_is_never_rewritten(tmp_path, capsys):
    import shutil

    from smartpack.cli import main

    session = tmp_path / "sample"
    shutil.copytree(REPO / "recordings" / "sample", session)
    before = (session / "station.toml").read_bytes()
    items = tmp_path / "order.csv"
    items.write_text("seq,name,w_mm,h_mm,d_mm\n1,milk,71,71,235\n")
    assert main(["assortment", str(items), "--config", str(session / "station.toml"), "--write"]) == 2
    assert "recordings stay as recorded" in capsys.readouterr().err
    assert (session / "station.toml").read_bytes() == before
    assert sorted(p.name for p in session.iterdir()) == ["container.db3", "journal.jsonl", "picker.db3", "station.toml"]


def test_write_config_keeps_the_files_comments(tmp_path):
    """calibrate/assortment --write update station.toml; an operator's notes in it stay."""
    from smartpack.station import write_config

    path = tmp_path / "station.toml"
    path.write_text("# cell 3, left station\n" + DEFAULT_TOML.replace("[picker]\n", "[picker]\n# box of 2026-11-02\n"))
    base = StationConfig()
    cfg = dataclasses.replace(base, picker=dataclasses.replace(base.picker, z_picker_m=0.987),
                              planning=dataclasses.replace(base.planning, goods_m=((0.07, 0.07, 0.2),)))
    write_config(path, cfg)
    text = path.read_text()
    assert text.startswith("# cell 3, left station\n") and "[picker]\n# box of 2026-11-02\n" in text
    assert load_config(path) == cfg
    # A file this build cannot read as TOML is replaced whole (its backup keeps it).
    path.write_text("not toml [")
    write_config(path, base)
    assert path.read_text() == DEFAULT_TOML and load_config(path) == base


def test_shelf_table_is_validated_and_may_be_missing():
    text = StationConfig().to_toml()
    assert "[shelf]" in text
    cfg = loads_config(text.replace("slots = 0", "slots = 3"))
    assert cfg.shelf.slots == 3 and cfg.shelf.slot_m == (0.4, 0.3)
    old = text[: text.index("[shelf]")]  # a file written before the shelf: no shelf
    assert loads_config(old).shelf.slots == 0
    shelf = text[text.index("[shelf]"):]
    # a [shelf] written before keep: none kept
    assert loads_config(text.replace(shelf, "[shelf]\nslots = 3\nslot_m = [0.4, 0.3]\n")).shelf == ShelfConfig(3)
    for bad, match in (("slots = -1", "shelf: slots must be an integer 0-20, got -1"),
                       ("slots = 1.5", "shelf.slots must be an integer"),
                       ("slot_m = [0.4, 0.0]", "shelf: slot_m must be two sides"),
                       ("keep = 1", "shelf: keep must be below slots"),
                       ("keep = -1", "shelf: keep must be a whole number")):
        with pytest.raises(ValueError, match=match):
            good = {"slots": "slots = 0", "slot_m": "slot_m = [0.4, 0.3]", "keep": "keep = 0"}
            good[bad.split(" =")[0]] = bad
            loads_config(text.replace(shelf, "[shelf]\n" + "\n".join(good.values()) + "\n"))
