"""deltaftc.memo: the per-process memo -- bounded, least recently used out first, one make per key
among concurrent callers, cleared on demand; `Identity` keys that a reused id() cannot match."""

from __future__ import annotations

import gc
import os
import signal
import threading
import time
import warnings

import pytest

from deltaftc.memo import Identity, Memo, memo


def test_bounded_and_least_recently_used_out_first():
    m: Memo[int] = Memo(maxsize=3)
    for k in "abc":
        m.get_or_make(k, lambda k=k: ord(k))
    assert m.keys() == ["a", "b", "c"]
    assert m.get_or_make("a", lambda: pytest.fail("made again")) == ord("a")  # a hit: "a" now the most recent
    assert m.get("b") == ord("b")  # so is "b"
    m.get_or_make("d", lambda: 4)  # pushes out "c", the least recently used
    assert len(m) == 3 and m.keys() == ["a", "b", "d"] and "c" not in m
    m.put("e", 5)
    assert m.keys() == ["b", "d", "e"]
    assert m.get("a", "gone") == "gone"


def test_clear_forgets_every_value():
    m: Memo[int] = Memo(maxsize=4)
    made = []
    for _ in range(2):
        m.get_or_make("k", lambda: made.append(1) or 7)
    assert made == [1]
    m.clear()
    assert len(m) == 0 and "k" not in m
    assert m.get_or_make("k", lambda: made.append(1) or 8) == 8 and made == [1, 1]


def test_maxsize_must_be_positive():
    with pytest.raises(ValueError, match="maxsize"):
        Memo(maxsize=0)


def test_concurrent_callers_make_each_key_once():
    m: Memo[object] = Memo(maxsize=16)
    made: dict[int, int] = {}
    lock = threading.Lock()
    start = threading.Barrier(24)

    def make(k: int) -> object:
        with lock:
            made[k] = made.get(k, 0) + 1
        time.sleep(0.02)  # long enough for every other caller of k to arrive meanwhile
        return object()

    got: list[tuple[int, object]] = []

    def caller(i: int) -> None:
        k = i % 3
        start.wait()
        v = m.get_or_make(k, lambda: make(k))
        with lock:
            got.append((k, v))

    threads = [threading.Thread(target=caller, args=(i,)) for i in range(24)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert made == {0: 1, 1: 1, 2: 1}
    assert len(got) == 24 and all(v is m.get(k) for k, v in got)  # every caller got the one value made
    assert not m._making  # no key left in the making


def test_a_make_that_raises_keeps_nothing():
    m: Memo[int] = Memo(maxsize=2)

    def boom() -> int:
        raise RuntimeError("no")

    with pytest.raises(RuntimeError):
        m.get_or_make("k", boom)
    assert "k" not in m and not m._making
    assert m.get_or_make("k", lambda: 3) == 3


def test_memo_decorator():
    calls = []

    @memo(maxsize=2)
    def double(x, scale=1):
        calls.append(x)
        return 2 * x * scale

    assert double(1) == 2 and double(1) == 2 and calls == [1]
    assert double(1, scale=3) == 6 and calls == [1, 1]  # keyword arguments are part of the key
    double(2)
    assert len(double.memo) == 2  # bounded: (1,) pushed out
    double(1)
    assert calls == [1, 1, 2, 1]
    double.cache_clear()
    assert len(double.memo) == 0
    assert double.__name__ == "double"


class _Obj:
    pass


def test_identity_keys_by_the_live_object_only():
    a, b = _Obj(), _Obj()
    assert Identity(a) == Identity(a) and hash(Identity(a)) == hash(Identity(a))
    assert Identity(a) != Identity(b)
    m: Memo[str] = Memo(maxsize=4)
    m.put(Identity(a), "a")
    assert m.get(Identity(a)) == "a" and m.get(Identity(b)) is None
    dead = Identity(a)
    del a
    gc.collect()
    assert dead() is None and dead == dead
    new = _Obj()
    fake = Identity(new)
    fake._hash = dead._hash  # a new object at the dead one's id()
    assert fake != dead and m.get(fake) is None


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_forked_child_gets_fresh_locks():
    """A child forked while a thread of the parent's is making a value makes its own (the parent's
    thread is not in the child to release the key's lock) and keeps the values made before."""
    m: Memo[str] = Memo(maxsize=4)
    m.put("old", "kept")
    inside, release = threading.Event(), threading.Event()

    def slow() -> str:
        inside.set()
        release.wait(10)
        return "parent"

    t = threading.Thread(target=m.get_or_make, args=("k", slow))
    t.start()
    assert inside.wait(10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # forking a process with threads: the point here
        pid = os.fork()
    if pid == 0:  # the child: a deadlock ends it by the alarm
        code = 1
        try:
            signal.alarm(10)
            if m.get_or_make("k", lambda: "child") == "child" and m.get("old") == "kept":
                code = 0
        finally:
            os._exit(code)
    release.set()
    t.join()
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert m.get("k") == "parent"
