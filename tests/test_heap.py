"""The C heap kept through a solve (planning.heap): the settings applied once for nested and
concurrent solves, restored by the last one out, and left alone where the user has tuned malloc."""

import sys
import threading

import numpy as np
import pytest

from hoist_ocp.planning import heap
from hoist_ocp.planning.heap import AFTER_SETTINGS, SOLVE_SETTINGS, HeapKeeper


class FakeLibc:
    """Records mallopt and malloc_trim calls; mallopt accepts every setting (returns 1)."""

    def __init__(self, accept=1):
        self.calls, self.accept = [], accept

    def mallopt(self, param, value):
        self.calls.append(("mallopt", param, value))
        return self.accept

    def malloc_trim(self, pad):
        self.calls.append(("trim", pad))
        return 1


def settings(calls):
    return tuple((param, value) for kind, *rest in calls if kind == "mallopt" for param, value in [rest])


@pytest.fixture
def clean_env(monkeypatch):
    for name in ("HOIST_OCP_HEAP", *heap.MALLOC_VARIABLES):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_nested_solves_set_the_heap_once_and_the_last_one_out_restores_and_trims(clean_env):
    libc = FakeLibc()
    keeper = HeapKeeper(libc)
    with keeper.kept() as outer:
        assert outer is True
        assert settings(libc.calls) == SOLVE_SETTINGS
        with keeper.kept() as inner:
            assert inner is True
        assert settings(libc.calls) == SOLVE_SETTINGS  # the inner exit restores nothing
    assert settings(libc.calls) == SOLVE_SETTINGS + AFTER_SETTINGS
    assert libc.calls[-1] == ("trim", 0)
    with keeper.kept():  # a later solve sets them again
        pass
    assert settings(libc.calls) == 2 * (SOLVE_SETTINGS + AFTER_SETTINGS)


def test_the_heap_is_restored_when_the_solve_raises(clean_env):
    libc = FakeLibc()
    keeper = HeapKeeper(libc)
    with pytest.raises(RuntimeError):
        with keeper.kept():
            raise RuntimeError("the solve failed")
    assert settings(libc.calls) == SOLVE_SETTINGS + AFTER_SETTINGS
    assert keeper.depth == 0


@pytest.mark.parametrize("name, value", [("HOIST_OCP_HEAP", "0"), ("MALLOC_TOP_PAD_", "1048576"),
                                         ("MALLOC_MMAP_THRESHOLD_", "65536"),
                                         ("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=1")])
def test_switched_off_or_tuned_by_the_user_the_heap_is_left_alone(clean_env, name, value):
    clean_env.setenv(name, value)
    libc = FakeLibc()
    with HeapKeeper(libc).kept() as applied:
        assert applied is False
    assert libc.calls == []


def test_without_glibc_or_with_a_refused_setting_nothing_is_claimed(clean_env):
    with HeapKeeper(None).kept() as applied:
        assert applied is False
    refusing = FakeLibc(accept=0)
    with HeapKeeper(refusing).kept() as applied:
        assert applied is False
    assert settings(refusing.calls) == SOLVE_SETTINGS  # none accepted: none restored


def test_concurrent_solves_keep_the_heap_until_the_last_ends(clean_env):
    libc = FakeLibc()
    keeper = HeapKeeper(libc)
    inside, release = threading.Barrier(3), threading.Event()

    def solve():
        with keeper.kept():
            inside.wait()
            release.wait()

    threads = [threading.Thread(target=solve) for _ in range(2)]
    for t in threads:
        t.start()
    inside.wait()  # both inside
    assert settings(libc.calls) == SOLVE_SETTINGS
    release.set()
    for t in threads:
        t.join()
    assert settings(libc.calls) == SOLVE_SETTINGS + AFTER_SETTINGS
    assert keeper.depth == 0


@pytest.mark.skipif(heap.glibc() is None, reason="glibc only")
def test_on_glibc_the_settings_are_accepted_and_large_arrays_reuse_the_heap(clean_env):
    import resource
    with heap.kept_heap() as applied:
        assert applied is True
        np.ones(4_000_000)  # 32 MB, from the heap now; freed, the heap keeps it
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(5):
            np.ones(4_000_000)
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    # a fresh mapping per array would fault its 7,800 pages each time
    assert faults < 2_000, faults
    assert sys.platform.startswith("linux")
