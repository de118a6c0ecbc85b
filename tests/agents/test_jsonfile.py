"""agents.jsonfile.read_json: each way a JSON file can be unreadable is one line naming it."""
import pytest

from agents.jsonfile import JsonFileError, read_json


@pytest.mark.parametrize("make, message", [
    (lambda p: None, "not found"),
    (lambda p: p.mkdir(), "is a folder, not a file"),
    (lambda p: p.write_bytes(b"\xff\xfe{}"), "not a UTF-8 text file"),
    (lambda p: p.write_text('{"a": 1,\n "b": }'), "not valid JSON (Expecting value at line 2)"),
])
def test_unreadable_files_name_the_problem(tmp_path, make, message):
    p = tmp_path / "x.json"
    make(p)
    with pytest.raises(JsonFileError) as e:
        read_json(p)
    assert str(e.value) == message


def test_a_valid_file_reads_as_json(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"a": [1, 2.5, null]}')
    assert read_json(p) == {"a": [1, 2.5, None]} and read_json(str(p)) == {"a": [1, 2.5, None]}
