"""Property tests of the cffi framing: any split of frames with garbage decodes to exactly the frames sent."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from host._shared import lib
from host.link import framing

seqs = st.integers(min_value=0, max_value=0xFFFF)
replies = st.one_of(
    st.builds(lambda s: (framing.simple(lib.LINK_T_OK, s), lib.LINK_T_OK, s), seqs),
    st.builds(
        lambda s, o, d: (framing.upload_chunk(s, o, d), lib.LINK_T_UPLOAD_CHUNK, s),
        seqs,
        st.integers(min_value=0, max_value=2**32 - 1),
        st.binary(max_size=1024),
    ),
    st.builds(
        lambda s, o: (framing.log_read(s, o, 512), lib.LINK_T_LOG_READ, s), seqs, st.integers(0, 2**32 - 1)
    ),
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(replies, st.binary(max_size=40)), min_size=1, max_size=8),
    st.lists(st.integers(min_value=1, max_value=700), min_size=1, max_size=20),
)
def test_frames_survive_garbage_and_any_split(
    items: list[tuple[tuple[bytes, int, int], bytes]], cuts: list[int]
) -> None:
    stream = b"".join(garbage + frame for (frame, _, _), garbage in items)
    d = framing.Decoder()
    got = []
    off = 0
    i = 0
    while off < len(stream):
        n = cuts[i % len(cuts)]
        got += d.feed(stream[off : off + n])
        off += n
        i += 1
    # requests decode through the same parser as replies (the firmware's view of the frames)
    assert [(r.type, r.seq) for r in got] == [(t, s) for (_, t, s), _ in items]


def test_sha256_matches_hashlib() -> None:
    import hashlib

    for data in (b"", b"abc", bytes(range(256)) * 300):
        assert framing.sha256(data) == hashlib.sha256(data).digest()
