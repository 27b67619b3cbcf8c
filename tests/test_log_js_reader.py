"""The log read by an independent reader: npm @mcap/core (tests/js/read.mjs).

Node.js and tests/js/node_modules are required (scripts/test installs them); without them
these tests FAIL with a message saying so, they are never skipped.
"""

from __future__ import annotations

import pytest
from _log_helpers import TOPICS, run_js, write_sample_log
from test_log_reader import kill9_log

from armctl.log.reader import open_log
from armctl.log.schemas import SCHEMAS


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    p = tmp_path_factory.mktemp("js") / "run.mcap"
    return p, write_sample_log(p, 300, chunk_size=32 * 1024)


@pytest.mark.parametrize("mode", ["indexed", "stream"])
def test_js_reader_sees_what_was_written(written, mode):
    p, w = written
    out = run_js("read.mjs", *(["--stream"] if mode == "stream" else []), str(p))
    assert out["reader"] == mode
    assert out["truncated"] is False and out["error"] is None
    assert out["profile"] == "armctl"
    topics = out["topics"]
    assert {t: v["count"] for t, v in topics.items()} == w["counts"]
    assert {t: v["schema"] for t, v in topics.items() if t in TOPICS} == TOPICS
    for t, v in topics.items():
        assert v["message_encoding"] == "json" and v["schema_encoding"] == "jsonschema"
        assert v["sequence_errors"] == 0 and v["decode_errors"] == 0, t
    assert topics["/tf"]["metadata"] == {"unit": "mm"}
    cmd = topics["/pressure/command"]
    assert int(cmd["first_ns"]) == w["start_ns"] and int(cmd["last_ns"]) == w["end_ns"]
    assert out["message_count"] == sum(w["counts"].values())
    for name, schema in out["schemas"].items():
        assert schema == SCHEMAS[name], name
    assert {a["name"]: (a["size"], a["media_type"]) for a in out["attachments"]} == {
        k: (len(d), mt) for k, (d, mt) in w["attachments"].items()
    }
    meta = out["metadata"]
    assert meta["run"] == w["metadata"]["run"]
    assert {k: v for k, v in meta["run_status"].items() if k != "closed_utc"} == (
        w["metadata"]["run_status"]
    )
    if mode == "indexed":
        st = out["statistics"]
        assert st["message_count"] == out["message_count"]
        assert st["attachment_count"] == 3 and st["metadata_count"] == 2
        assert st["chunk_count"] > 1


def test_js_stream_reader_agrees_with_ours_on_a_kill_9_log(tmp_path):
    p = kill9_log(tmp_path, seconds=2.2)
    ours = open_log(p)
    assert ours.truncated
    out = run_js("read.mjs", "--stream", str(p))
    assert out["truncated"] is True
    assert {t: v["count"] for t, v in out["topics"].items()} == {
        t: i.count for t, i in ours.topics().items()
    }
    assert out["topics"]["/pressure/command"]["count"] >= 100
    assert out["metadata"] == ours.metadata()
    assert [a["name"] for a in out["attachments"]] == [a.name for a in ours.attachments()]
