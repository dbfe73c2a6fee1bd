"""Stored study records: written by the study commands, read back by the report, never trusted blindly."""

import json

import pytest

from modelgen.analysis.batch import ResultStore
from modelgen.analysis.montecarlo import Draws, monte_carlo
from modelgen.analysis.records import read_records, record, write_record
from modelgen.errors import ModelgenError
from modelgen.report.document import _study_sections


@pytest.fixture(scope="module")
def mc_record(sprinta_study, tmp_path_factory):
    store = ResultStore(tmp_path_factory.mktemp("runs"))
    summary = monte_carlo(sprinta_study, [("pid", "simplified")], Draws(2, seed=3), store, tests=("straight_line",))
    return record("montecarlo", sprinta_study, sprinta_study.study_plant.name, summary)


def test_report_shows_the_stored_monte_carlo(sprinta, sprinta_study, mc_record, tmp_path):
    path = write_record(mc_record, tmp_path / "montecarlo.json")
    records, notes = read_records(tmp_path, sprinta.hash)
    assert notes == [] and set(records) == {"montecarlo"}
    (sec,) = _study_sections(sprinta, records, notes)
    (row,) = mc_record["rows"]
    (cells,) = sec.tables[0].rows
    assert cells[3] == "2" and cells[4] == "/".join(f"{x:.0f}" for x in row["max_percentiles"]["50"])
    # each controller's bandwidth, read back from the gains its runs had: on the calibrated plant
    # every law runs at the study's one shared bandwidth
    shared = sprinta_study.study_plan.experiment.bandwidth
    assert mc_record["runs"]["footing"] == "shared" and row["bandwidth_rad_s"] == pytest.approx(shared, rel=1e-4)
    assert cells[2] == f"{shared:.2f}" and f"shared bandwidth of {shared:.2f} rad/s" in sec.text[0]
    assert sec.figures[0].png.startswith(b"\x89PNG")
    assert str(path) in sec.text[0]


def test_a_record_of_another_description_is_left_out(sprinta, mc_record, tmp_path):
    write_record({**mc_record, "description_hash": "0" * 64}, tmp_path / "montecarlo.json")
    records, notes = read_records(tmp_path, sprinta.hash)
    assert records == {} and "another description" in notes[0]
    (sec,) = _study_sections(sprinta, records, notes)
    assert sec.title == "Stored studies" and notes[0] in sec.text


@pytest.mark.parametrize(
    "text, message",
    [
        ("not json", r"montecarlo\.json: \(file\): is not readable JSON"),
        ("[1, 2]", r"montecarlo\.json: \(file\): must be a JSON object"),
        ('{"format": 1, "kind": "sensitivity"}', r"montecarlo\.json: kind: must be 'montecarlo'"),
    ],
)
def test_a_malformed_record_is_a_one_line_error(sprinta, tmp_path, text, message):
    (tmp_path / "montecarlo.json").write_text(text)
    with pytest.raises(ModelgenError, match=message):
        read_records(tmp_path, sprinta.hash)


def test_rows_with_a_missing_field_are_a_one_line_error(sprinta, mc_record, tmp_path):
    broken = json.loads(json.dumps(mc_record))
    del broken["rows"][0]["max_percentiles"]
    write_record(broken, tmp_path / "montecarlo.json")
    with pytest.raises(ModelgenError, match=r"montecarlo\.json: rows\.0\.max_percentiles: Field required; re-run"):
        read_records(tmp_path, sprinta.hash)
    broken = json.loads(json.dumps(mc_record))
    broken["rows"][0]["runs"] = "many"
    write_record(broken, tmp_path / "montecarlo.json")
    with pytest.raises(ModelgenError, match=r"montecarlo\.json: rows\.0\.runs: Input should be a valid integer"):
        read_records(tmp_path, sprinta.hash)


def test_a_file_that_is_not_a_record_is_never_replaced(mc_record, tmp_path):
    mine = tmp_path / "montecarlo.json"
    mine.write_text('{"my": "notes"}')
    with pytest.raises(ModelgenError, match="modelgen did not write it"):
        write_record(mc_record, mine)
    assert mine.read_text() == '{"my": "notes"}'


def test_report_shows_the_pil_instruction_counts(sprinta, sprinta_study, tmp_path):
    """A real PIL record (PID on the straight line, the target under QEMU) and its report section."""
    from codegen_support import need

    from modelgen.analysis.pil import pil_study

    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    body = pil_study(sprinta_study, [("pid", "simplified")], ("straight_line",))
    write_record(record("pil", sprinta_study, sprinta_study.study_plant.name, body), tmp_path / "pil.json")
    records, notes = read_records(tmp_path, sprinta.hash)
    (sec,) = _study_sections(sprinta, records, notes)
    (row,) = body["rows"]
    assert row["samples"] == len(row["per_sample"]) > 1000
    assert max(row["per_sample"]) == row["max"] and min(row["per_sample"]) == row["min"]
    (cells,) = sec.tables[0].rows
    assert cells[5] == str(row["max"]) and cells[6] == "-"  # no budget sweep given
    assert sec.figures[0].png.startswith(b"\x89PNG")
