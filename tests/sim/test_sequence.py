from __future__ import annotations

import pytest

from sim.errors import SequenceError
from sim.sequence import REQUIRED_COLUMNS, FolderCsvSequence
from tests.conftest import SENECA


def test_embedded_seneca_sequence():
    seq = FolderCsvSequence(SENECA)
    items = list(seq)
    assert len(seq) == len(items) == 164 and seq.hfov_deg == pytest.approx(73.7)
    assert items[0].t_us == 0 and all(b.t_us > a.t_us for a, b in zip(items, items[1:]))
    assert all(it.image_path.is_file() for it in items)


def write_csv(folder, header, rows):
    folder.mkdir(exist_ok=True)
    (folder / "flight.csv").write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")


def test_missing_column_is_named(tmp_path):
    header = [c for c in REQUIRED_COLUMNS if c != "agl_m"]
    write_csv(tmp_path / "s", header, [["a.jpg", "2020-01-01T00:00:00", "1", "2", "3"]])
    with pytest.raises(SequenceError, match=r"flight.csv: missing column\(s\) agl_m"):
        FolderCsvSequence(tmp_path / "s")


def test_bad_values_are_named_with_their_line(tmp_path):
    row = ["a.jpg", "2020-01-01T00:00:00", "41.0", "north", "10", "60"]
    write_csv(tmp_path / "s", list(REQUIRED_COLUMNS), [row])
    with pytest.raises(SequenceError, match=r"flight.csv:2: column 'center_lon' is not a number: 'north'"):
        FolderCsvSequence(tmp_path / "s")
    write_csv(tmp_path / "s", list(REQUIRED_COLUMNS), [["a.jpg", "yesterday", "41", "-83", "10", "60"]])
    with pytest.raises(SequenceError, match="not ISO 8601"):
        FolderCsvSequence(tmp_path / "s")


def test_missing_folder_or_csv(tmp_path):
    with pytest.raises(SequenceError, match="does not exist"):
        FolderCsvSequence(tmp_path / "nope")
    with pytest.raises(SequenceError, match="flight.csv: sequence CSV does not exist"):
        FolderCsvSequence(tmp_path)


ROW = ["a.jpg", "2020-01-01T00:00:00", "41.0", "-83.0", "10", "60"]


def test_the_field_of_view_comes_from_the_footprint_without_camera_json(tmp_path, caplog):
    caplog.set_level("INFO", logger="sim.sequence")
    write_csv(tmp_path / "s", [*REQUIRED_COLUMNS, "footprint_width_m"], [[*ROW, "90"], [*ROW[:1], "2020-01-01T00:00:05",
                                                                         *ROW[2:], "90"]])
    seq = FolderCsvSequence(tmp_path / "s")
    assert seq.hfov_deg == pytest.approx(73.74, abs=0.01)  # 2 atan(90 / 120)
    assert "field of view 73.7 deg from footprint_width_m" in caplog.text


def test_a_footprint_that_disagrees_with_camera_json_is_a_warning(tmp_path, caplog):
    write_csv(tmp_path / "s", [*REQUIRED_COLUMNS, "footprint_width_m"], [[*ROW, "60"]])
    (tmp_path / "s" / "camera.json").write_text('{"hfov_deg": 73.7}')
    seq = FolderCsvSequence(tmp_path / "s")
    assert seq.hfov_deg == pytest.approx(73.7)
    assert "give a field of view of 53.1 deg, camera.json says 73.7 deg (used)" in caplog.text


def test_without_camera_json_or_footprint_the_replay_names_all_three_ways(tmp_path):
    from sim.replay import replay

    write_csv(tmp_path / "s", list(REQUIRED_COLUMNS), [ROW])
    seq = FolderCsvSequence(tmp_path / "s")
    assert seq.hfov_deg is None
    with pytest.raises(SequenceError, match=r"field of view unknown: give --hfov-deg, a camera.json .* or a "
                                            r"footprint_width_m column in flight.csv"):
        replay(seq, tmp_path / "map.tif")


def test_unused_and_unknown_columns_are_noted(tmp_path, caplog):
    caplog.set_level("INFO", logger="sim.sequence")
    write_csv(tmp_path / "s", [*REQUIRED_COLUMNS, "gps_lat", "agl"], [[*ROW, "41.0", "60"]])
    FolderCsvSequence(tmp_path / "s")
    notes = {r.levelname: r.getMessage() for r in caplog.records if r.name == "sim.sequence"}
    assert "column(s) not used: gps_lat: the photo's own GNSS" in notes["INFO"]
    assert "unknown column(s) agl ignored (known: file, time" in notes["WARNING"]


def test_a_bad_footprint_is_named(tmp_path):
    write_csv(tmp_path / "s", [*REQUIRED_COLUMNS, "footprint_width_m"], [[*ROW, "-5"]])
    with pytest.raises(SequenceError, match=r"flight.csv:2: footprint_width_m and agl_m must be > 0, got -5.0"):
        FolderCsvSequence(tmp_path / "s")
