"""Damaged copies of the sample bag (truncated, bit-flipped, half-written): `bag info`, `bag repair` and
`replay` never crash, say what they could not read, and keep every message of the intact chunks (all of
those before the damage, and those after it where the file's structure survives)."""
import random
import shutil

import pytest
from conftest import ROOT

from ems_dp.cli import main
from ems_dp.recording.bag import mcap_file, read_messages, recover
from ems_dp.recording.replay import load_recording

SAMPLE = ROOT / "bags" / "vail_to_golden_1903s"


def _chunks(path):
    """(start offset, end offset, the messages' log times) of each chunk of an intact MCAP file."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk
    out = []
    with open(path, "rb") as fh:
        reader = StreamReader(fh, emit_chunks=True)
        pos = fh.tell()
        for rec in reader.records:
            end = fh.tell()
            if isinstance(rec, Chunk):
                out.append((pos, end, [r.log_time for r in breakup_chunk(rec) if hasattr(r, "log_time")]))
            pos = end
    return out


@pytest.fixture(scope="module")
def original():
    path = mcap_file(SAMPLE)
    return path, [(t, ts) for t, _m, ts in read_messages(SAMPLE)], _chunks(path)


def _copy(tmp_path, data):
    bag = tmp_path / "bag"
    shutil.copytree(SAMPLE, bag)
    mcap_file(bag).write_bytes(data)
    return bag


@pytest.mark.parametrize("seed", range(2))
def test_flipped_bytes_lose_only_their_chunks(tmp_path, original, capsys, seed):
    path, messages, chunks = original
    data = bytearray(path.read_bytes())
    rng = random.Random(seed)
    lo, hi = chunks[1][0], chunks[-1][1]            # inside the data chunks (the first holds the schemas)
    hits = sorted(rng.randrange(lo, hi) for _ in range(20))
    for i in hits:
        data[i] ^= 1 << rng.randrange(8)
    bag = _copy(tmp_path, bytes(data))
    damage = {}
    got = {(t, ts) for t, _m, ts in read_messages(bag, damage=damage)}
    assert damage["damaged_chunks"] > 0 or damage["truncated"]
    # every message of a chunk before the first damaged byte is there, and nothing the bag did not hold
    first = next(c for c in chunks if c[1] > hits[0])
    before = {ts for c in chunks if c[1] <= first[0] for ts in c[2]}
    assert {m for m in messages if m[1] in before} <= got <= set(messages)
    # the commands say so and end normally
    assert main(["bag", "info", str(bag)]) == 0
    assert "damage" in capsys.readouterr().out
    code = main(["replay", str(bag), "--quiet", "--allow-differences"])
    out, err = capsys.readouterr()
    assert code in (0, 2) and "Traceback" not in out + err
    if code == 0:
        assert "the bag is damaged" in out
    assert main(["bag", "repair", str(bag)]) == 0
    assert {(t, ts) for t, _m, ts in read_messages(bag)} == got      # the repaired file holds what was read


@pytest.mark.parametrize("cut", [0.9, 0.5, 0.1])
def test_truncated_bag_keeps_everything_before_the_cut(tmp_path, original, capsys, cut):
    path, messages, chunks = original
    data = path.read_bytes()
    n = int(len(data) * cut)
    bag = _copy(tmp_path, data[:n])
    got = [(t, ts) for t, _m, ts in read_messages(bag)]
    whole = {ts for c in chunks if c[1] <= n for ts in c[2]}
    assert [m for m in messages if m[1] in whole] == [m for m in got if m[1] in whole]
    assert main(["bag", "info", str(bag)]) == 0
    capsys.readouterr()


def test_half_written_chunk_and_garbage_tail(tmp_path, original):
    """A recorder killed inside a chunk, and a file with garbage after it: read up to the last whole chunk."""
    path, messages, chunks = original
    data = path.read_bytes()
    mid = (chunks[3][0] + chunks[3][1]) // 2
    bag = _copy(tmp_path, data[:mid] + bytes(random.Random(1).randrange(256) for _ in range(5000)))
    _s, _c, msgs, truncated, _bad = recover(mcap_file(bag))
    assert truncated
    assert {m.log_time for m in msgs} >= {ts for c in chunks[:3] for ts in c[2]}
    rec = load_recording(bag)
    assert rec.damaged and rec.describe_damage()
