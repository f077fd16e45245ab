"""Bin packing and the executors, on fake localizers (cv2 work, sleeps, a failing step).

Every blocking call has a timeout, so a deadlock fails a test instead of hanging it. No timing
is asserted: only orderings, counts and results, which hold however loaded the machine is.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing as mp
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from needle_gym.config import LOCALIZER_MODES
from needle_gym.pipeline.executors import (
    EXECUTORS,
    THREAD_EXECUTORS,
    THREAD_PREFIX,
    BinPackedExecutor,
    PipelineError,
    StagePipeline,
    bin_of_step,
    bin_times,
    make_executor,
    measure_throughput,
    pack_bins,
    replay,
    results_equal,
    run_sequential,
    time_steps,
)
from needle_gym.pipeline.processes import ProcessExecutor

TIMEOUT_S = 10.0
_events = itertools.count()  # a global event clock: next() is atomic under the GIL


@dataclass(frozen=True)
class FakeResult:
    checksum: float
    peak: int
    extra: float


class FakeLocalizer:
    """Five cv2/NumPy steps (cv2 and sleep release the GIL), one of them failing on request."""

    def __init__(self, sleep_s: float = 0.0, fail_on: int | None = None, log: bool = False):
        self.sleep_s, self.fail_on, self.log = sleep_s, fail_on, log
        self.events: list[tuple[int, int, str, str, str]] = []  # (clock, frame, step, edge, th)

    def start(self, image, gain=1.0):
        return {"img": image.astype(np.float32) * gain, "id": int(image[0, 0]), "extra": 0.0}

    def _wrap(self, name, fn):
        def step(state):
            if self.log:
                self.events.append(self._event(state, name, "begin"))
            fn(state)
            if self.sleep_s:
                time.sleep(self.sleep_s)
            if self.log:
                self.events.append(self._event(state, name, "end"))

        return name, step

    def _event(self, state, name, edge):
        return next(_events), state["id"], name, edge, threading.current_thread().name

    def _boom(self, state):
        if state["id"] == self.fail_on:
            raise ValueError(f"bad frame {state['id']}")

    def steps(self):
        raw = [
            ("blur", lambda s: s.update(img=cv2.GaussianBlur(s["img"], (5, 5), 1.5))),
            ("median", lambda s: s.update(img=cv2.medianBlur(s["img"], 5))),
            ("boom", self._boom),
            ("sobel", lambda s: s.update(img=np.abs(cv2.Sobel(s["img"], cv2.CV_32F, 1, 0)))),
            ("stats", lambda s: s.update(extra=float(np.percentile(s["img"], 90)))),
        ]
        return [self._wrap(n, f) for n, f in raw]

    def finish(self, state):
        img = state["img"]
        return FakeResult(float(img.sum()), int(np.argmax(img)), state["extra"])


def make_frames(n: int, seed: int = 0, size: int = 48) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, (size, size), dtype=np.uint8) for _ in range(n)]
    for i, f in enumerate(frames):
        f[0, 0] = i  # the frame id, read back by the fake steps
    return frames


def pipeline_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(THREAD_PREFIX) and t.is_alive()]


@pytest.fixture(autouse=True)
def no_leaked_threads():
    assert not pipeline_threads() and not mp.active_children()
    yield
    assert not pipeline_threads(), "a pipeline thread outlived its test"
    assert not mp.active_children(), "a worker process outlived its test"


# ----------------------------------------------------------------------------- packing


def brute_force_bins(times, k):
    """Every contiguous split into min(k, n) non-empty bins; the one with the smallest max."""
    n = len(times)
    best = (math.inf, None)
    for cuts in itertools.combinations(range(1, n), min(k, n) - 1):
        edges = [0, *cuts, n]
        bins = [list(range(a, b)) for a, b in zip(edges, edges[1:], strict=False)]
        best = min(best, (max(bin_times(times, bins)), bins), key=lambda c: c[0])
    return best[1]


def test_pack_bins_is_optimal_against_brute_force():
    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(1, 9))
        k = int(rng.integers(1, 6))
        times = rng.exponential(3.0, n).round(int(rng.integers(0, 3))).tolist()
        bins = pack_bins(times, k)
        assert [i for b in bins for i in b] == list(range(n))  # contiguous, ordered, complete
        assert len(bins) == min(k, n) and all(bins)
        best = max(bin_times(times, brute_force_bins(times, k)))
        assert max(bin_times(times, bins)) == pytest.approx(best, abs=1e-9)


def test_pack_bins_on_table_one_beats_the_papers_split():
    # Table I means; the paper's bins P1..P4 (its P2 starts at parameter tuning).
    table_ms = [2.51, 0.92, 7.43, 0.42, 1.98, 0.10, 3.99, 0.31, 7.25, 0.31, 1.70, 3.31]
    paper = [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11]]
    bins = pack_bins(table_ms, 4)
    assert max(bin_times(table_ms, bins)) <= max(bin_times(table_ms, paper))
    assert bin_of_step(bins) == sorted(bin_of_step(bins)) and len(bin_of_step(bins)) == 12


@pytest.mark.parametrize(
    ("times", "k"), [([], 2), ([1.0, float("nan")], 2), ([1.0, -1.0], 2), ([1.0], 0), ([1.0], 1.5)]
)
def test_pack_bins_rejects_bad_input(times, k):
    with pytest.raises(ValueError):
        pack_bins(times, k)


def test_time_steps_reports_every_step_and_sees_a_slow_one():
    class Slow(FakeLocalizer):
        def steps(self):
            return [*super().steps(), ("nap", lambda s: time.sleep(0.004))]

    loc = Slow()
    timings = time_steps(loc, make_frames(6), n_warmup=1)
    assert [t.name for t in timings] == [n for n, _ in loc.steps()]
    assert all(t.n_samples == 6 for t in timings)
    assert timings[-1].mean_ms >= 4.0  # sleep never returns early
    with pytest.raises(ValueError, match="frame"):
        time_steps(loc, [])


def test_time_steps_mean_and_population_std_on_a_scripted_clock(monkeypatch):
    # a clock that only the "nap" step advances, by 1, 2, .. 6 ms on the timed frames (the
    # warm-up frame's nap first): its mean is 3.5 ms and its population std sqrt(35/12) ms;
    # the other steps take no time at all
    from needle_gym.pipeline import packing

    now = [0.0]
    naps = iter([9.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])

    class Nap(FakeLocalizer):
        def steps(self):
            return [*super().steps(), ("nap", lambda s: now.__setitem__(0, now[0] + next(naps)))]

    monkeypatch.setattr(packing, "time", type("Clock", (), {
        "perf_counter": staticmethod(lambda: now[0] / 1e3)}))
    timings = time_steps(Nap(), make_frames(6), n_warmup=1)
    nap = timings[-1]
    assert nap.name == "nap" and nap.n_samples == 6
    assert nap.mean_ms == pytest.approx(3.5) and nap.std_ms == pytest.approx(math.sqrt(35 / 12))
    assert all(t.mean_ms == 0.0 and t.std_ms == 0.0 for t in timings[:-1])


# ----------------------------------------------------------------------------- executors


@pytest.mark.parametrize("kind", THREAD_EXECUTORS)  # processes: whole frames, no bins
@pytest.mark.parametrize("k", [1, 2, 3])
def test_results_in_order_and_equal_to_sequential(kind, k):
    loc, frames = FakeLocalizer(), make_frames(25)
    expected = run_sequential(loc, frames, start_kwargs={"gain": 0.5})
    bins = pack_bins([1.0] * len(loc.steps()), k)
    with make_executor(loc, bins, kind=kind, result_timeout_s=TIMEOUT_S) as ex:
        t0 = time.perf_counter()
        outs = list(ex.process(frames, start_kwargs={"gain": 0.5}))
        t1 = time.perf_counter()
        again = list(ex.map(frames[:5], start_kwargs={"gain": 0.5}))  # reusable
        assert len(ex.threads) == k
    assert [o.index for o in outs] == list(range(25))
    assert [o.result for o in outs] == expected
    assert again == expected[:5]
    # each frame arrived (in submission order) and was done within the call, on its clock
    arrivals = [o.arrival_s for o in outs]
    assert arrivals == sorted(arrivals)
    assert all(t0 <= o.arrival_s <= o.done_s <= t1 for o in outs)
    assert expected != run_sequential(loc, frames)  # the start kwargs did reach start()


def test_binpacked_staggers_frames_by_the_first_bin():
    loc = FakeLocalizer(sleep_s=0.003, log=True)
    bins = [[0], [1, 2], [3], [4]]
    with BinPackedExecutor(loc, bins, result_timeout_s=TIMEOUT_S) as ex:
        assert list(ex.map(make_frames(12))) == run_sequential(FakeLocalizer(), make_frames(12))
    ev = {(f, s, e): (c, th) for c, f, s, e, th in loc.events}
    for n in range(1, 12):  # frame n starts only after frame n-1 has finished bin 1
        assert ev[(n, "blur", "begin")][0] > ev[(n - 1, "blur", "end")][0]
    for n in range(12):  # each frame stays on one thread through all its bins
        assert len({th for c, f, s, e, th in loc.events if f == n}) == 1
    overlapped = any(ev[(n + 1, "blur", "begin")][0] < ev[(n, "stats", "end")][0]
                     for n in range(11))
    assert overlapped  # frames really were in flight together


def test_stage_pipeline_runs_each_bin_on_its_own_thread():
    loc = FakeLocalizer(log=True)
    bins = [[0, 1], [2, 3], [4]]
    with StagePipeline(loc, bins, result_timeout_s=TIMEOUT_S) as ex:
        list(ex.map(make_frames(8)))
    for b, idx in enumerate(bins):
        names = {loc.steps()[i][0] for i in idx}
        threads = {th for _, _, s, _, th in loc.events if s in names}
        assert threads == {f"{THREAD_PREFIX}-stage-bin{b}"}


@pytest.mark.parametrize("kind", EXECUTORS)
def test_exception_reaches_caller_with_frame_index(kind):
    loc, frames = FakeLocalizer(fail_on=7), make_frames(20)
    expected = run_sequential(FakeLocalizer(), frames[:7])
    got = []
    with pytest.raises(PipelineError) as info:  # noqa: PT012
        with make_executor(loc, [[0, 1], [2], [3, 4]], kind=kind, result_timeout_s=TIMEOUT_S) as ex:
            for r in ex.map(frames):
                got.append(r)
    assert info.value.frame_index == 7 and info.value.step == "boom"
    assert isinstance(info.value.__cause__, ValueError)
    assert got == expected  # everything before the bad frame came out, in order
    assert not any(t.is_alive() for t in ex.threads)


def test_exception_surfaces_on_submit_and_get_in_stream_mode():
    loc = FakeLocalizer(fail_on=2)
    with BinPackedExecutor(loc, [[0, 1, 2], [3, 4]], result_timeout_s=TIMEOUT_S) as ex:
        for f in make_frames(3):
            ex.submit(f, timeout_s=TIMEOUT_S)
        assert [ex.get().index, ex.get().index] == [0, 1]
        with pytest.raises(PipelineError) as info:
            ex.get()
        assert info.value.frame_index == 2
        with pytest.raises(PipelineError):
            ex.submit(make_frames(1)[0])


@pytest.mark.parametrize("kind", EXECUTORS)
def test_no_thread_survives_break_interrupt_or_unmanaged_use(kind):
    loc, frames = FakeLocalizer(sleep_s=0.002), make_frames(30)
    ex = make_executor(loc, [[0, 1], [2, 3], [4]], kind=kind, result_timeout_s=TIMEOUT_S)
    for _ in ex.map(frames):  # not in a with block: map() owns the threads
        break
    assert ex.threads and not any(t.is_alive() for t in ex.threads)
    with pytest.raises(KeyboardInterrupt):  # noqa: PT012
        with make_executor(loc, [[0, 1], [2, 3], [4]], kind=kind) as ex2:
            for i, _ in enumerate(ex2.map(frames)):
                if i == 3:
                    raise KeyboardInterrupt
    assert not any(t.is_alive() for t in ex2.threads)
    with pytest.raises(RuntimeError, match="closed"):
        ex2.submit(frames[0])


def test_break_or_failing_source_inside_with_block_leaves_executor_reusable():
    loc, frames = FakeLocalizer(sleep_s=0.002), make_frames(20)

    def source():
        yield from frames[:8]
        raise OSError("camera unplugged")

    with BinPackedExecutor(loc, [[0, 1], [2, 3], [4]], result_timeout_s=TIMEOUT_S) as ex:
        for _ in ex.map(frames):
            break
        with pytest.raises(OSError, match="unplugged"):
            list(ex.map(source()))
        assert list(ex.map(frames[:6])) == run_sequential(loc, frames[:6])
        assert ex.n_outstanding == 0


def test_backpressure_bounds_frames_in_flight():
    seen: list[int] = []  # frames held by the executor, seen from inside start()
    box = {}

    class Counting(FakeLocalizer):
        def start(self, image, gain=1.0):
            seen.append(box["ex"].n_outstanding)
            return super().start(image, gain)

    loc, frames = Counting(sleep_s=0.001), make_frames(40)
    bins = [[0, 1], [2, 3], [4]]
    with BinPackedExecutor(loc, bins, max_in_flight=4, result_timeout_s=TIMEOUT_S) as ex:
        box["ex"] = ex
        for f in frames[:4]:
            ex.submit(f, timeout_s=TIMEOUT_S)
        with pytest.raises(TimeoutError, match="backpressure"):  # nobody is consuming
            ex.submit(frames[4], timeout_s=0.2)
        assert ex.n_outstanding == 4
        outs = []
        consumer = threading.Thread(target=lambda: outs.extend(ex.get() for _ in range(39)))
        consumer.start()
        for f in frames[5:]:  # a producer faster than the pipeline is held back
            ex.submit(f, timeout_s=TIMEOUT_S)
            seen.append(ex.n_outstanding)
        consumer.join(TIMEOUT_S)
    assert not consumer.is_alive()
    assert len(seen) == 39 + 35 and max(seen) <= 4
    assert [o.index for o in outs] == list(range(39))
    assert [o.result for o in outs] == run_sequential(loc, frames[:4] + frames[5:])


@pytest.mark.parametrize("kind", EXECUTORS)
def test_real_time_mode_drops_stale_frames(kind):
    loc, frames = FakeLocalizer(sleep_s=0.004), make_frames(60)
    expected = run_sequential(FakeLocalizer(), frames)
    with make_executor(loc, [[0, 1], [2, 3], [4]], kind=kind, drop_stale=True,
                       result_timeout_s=TIMEOUT_S) as ex:
        for f in frames:  # a source far faster than the pipeline: never blocks
            ex.submit(f, timeout_s=0.5)
        ex.end_input()
        outs = list(ex.results())
        dropped = ex.n_dropped
    idx = [o.index for o in outs]
    assert idx == sorted(set(idx)) and idx[-1] == 59  # in order, and the newest frame is kept
    assert dropped > 0 and dropped + len(outs) == 60
    assert all(o.result == expected[o.index] for o in outs)


def test_one_bin_equals_sequential_and_bad_bins_are_rejected():
    loc, frames = FakeLocalizer(), make_frames(10)
    with BinPackedExecutor(loc, None, result_timeout_s=TIMEOUT_S) as ex:
        assert len(ex.threads) == 1
        assert list(ex.map(frames)) == run_sequential(loc, frames)
    for bad in ([[0, 1], [3, 4]], [[1, 0], [2, 3, 4]], [[0, 1, 2, 3, 4], []]):
        with pytest.raises(ValueError, match="bins"):
            BinPackedExecutor(loc, bad)
    with pytest.raises(ValueError, match="kind"):
        make_executor(loc, None, kind="gpu")


def test_measure_throughput_and_cv2_threads_restored():
    before = cv2.getNumThreads()
    loc, frames = FakeLocalizer(), make_frames(12)
    tp = measure_throughput(StagePipeline(loc, [[0, 1, 2], [3, 4]], cv2_threads=1), frames)
    assert tp.results == run_sequential(loc, frames)
    assert tp.fps > 0 and np.isfinite(tp.latency_mean_ms) and tp.latency_mean_ms > 0
    assert cv2.getNumThreads() == before


def test_failing_start_is_reported_as_step_start():
    loc, frames = FakeLocalizer(), make_frames(4)
    with pytest.raises(PipelineError) as info:  # noqa: PT012
        with StagePipeline(loc, [[0, 1], [2, 3, 4]], result_timeout_s=TIMEOUT_S) as ex:
            list(ex.map([frames[0], None, frames[2]]))
    assert (info.value.frame_index, info.value.step) == (1, "start")
    assert isinstance(info.value.__cause__, AttributeError)


def test_replay_paces_a_live_source_and_measures_latency():
    loc, frames = FakeLocalizer(sleep_s=0.002), make_frames(30)
    expected = run_sequential(FakeLocalizer(), frames)
    bins = [[0, 1], [2, 3], [4]]
    ex = BinPackedExecutor(loc, bins, drop_stale=True, result_timeout_s=TIMEOUT_S)
    with ex:
        outs = replay(ex, frames, fps=2000.0)  # far faster than 10 ms of sleeps per frame
    assert outs[-1].index == 29 and len(outs) + ex.n_dropped == 30
    assert all(o.result == expected[o.index] and o.latency_s > 0 for o in outs)
    slow = BinPackedExecutor(loc, bins, drop_stale=True, result_timeout_s=TIMEOUT_S)
    with slow:
        outs = replay(slow, frames[:5], fps=20.0)  # slower than the pipeline: nothing dropped
    assert [o.index for o in outs] == list(range(5)) and slow.n_dropped == 0
    with pytest.raises(ValueError, match="fps"):
        replay(slow, frames, fps=0.0)


def test_results_equal_compares_arrays_exactly_and_ignores_named_fields():
    @dataclass(frozen=True)
    class R:
        tip: np.ndarray | None
        angle: float
        step_ms: dict

    a = R(np.array([1.0, 2.0]), 30.0, {"x": 1.0})
    assert results_equal(a, R(np.array([1.0, 2.0]), 30.0, {"x": 1.0}))
    assert not results_equal(a, R(np.array([1.0, 2.0]), 30.0, {"x": 2.0}))
    assert results_equal(a, R(np.array([1.0, 2.0]), 30.0, {"x": 2.0}), ignore=("step_ms",))
    assert not results_equal(a, R(np.array([1.0, 2.0 + 1e-12]), 30.0, {"x": 1.0}))
    assert not results_equal(a, R(np.array([1, 2]), 30.0, {"x": 1.0}))  # dtype differs
    assert not results_equal(a, R(None, 30.0, {"x": 1.0}))
    assert results_equal(R(None, float("nan"), {}), R(None, float("nan"), {}))


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_real_localizer_pipelined_equals_localize(mode):
    from needle_gym.localization.localizer import STEP_NAMES, Localizer

    rng = np.random.default_rng(3)
    frames = []
    for i in range(6):  # speckle and a bright needle at 30 deg whose tip advances
        img = cv2.GaussianBlur(rng.rayleigh(40.0, (240, 320)).astype(np.float32), (0, 0), 1.2)
        cv2.line(img, (20, 30), (120 + 10 * i, 30 + int((100 + 10 * i) * 0.577)), 230.0, 3)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    loc = Localizer(mode=mode, reference_angle_deg=30.0)
    expected = [loc.localize(f) for f in frames]
    timings = time_steps(loc, frames[:2])
    assert [t.name for t in timings] == list(STEP_NAMES)
    bins = pack_bins([t.mean_ms for t in timings], 4)
    for kind in EXECUTORS:
        with make_executor(loc, bins, kind=kind, result_timeout_s=30.0) as ex:
            got = list(ex.map(frames))
        assert all(results_equal(a, b, ignore=("step_ms",)) for a, b in zip(got, expected,
                                                                            strict=True))
    assert any(r.detected for r in expected)  # the comparison covers found needles too


# ----------------------------------------------------------------------------- processes


def test_processes_equal_sequential_in_order_and_leave_no_child():
    loc, frames = FakeLocalizer(), make_frames(30)
    expected = run_sequential(loc, frames, start_kwargs={"gain": 0.5})
    with ProcessExecutor(loc, n_workers=2, result_timeout_s=TIMEOUT_S) as ex:
        assert len(ex.processes) == 2 and all(p.is_alive() for p in ex.processes)
        outs = list(ex.process(frames, start_kwargs={"gain": 0.5}))
        again = list(ex.map(frames[:4]))  # reusable, and the kwargs are per call
    assert [o.index for o in outs] == list(range(30))
    assert [o.result for o in outs] == expected
    assert again == run_sequential(loc, frames[:4])
    assert not mp.active_children() and all(p.exitcode == 0 for p in ex.processes)


def test_processes_exception_carries_frame_index_and_stops_children():
    loc, frames = FakeLocalizer(fail_on=7), make_frames(20)
    got = []
    with pytest.raises(PipelineError) as info:  # noqa: PT012
        with ProcessExecutor(loc, n_workers=2, result_timeout_s=TIMEOUT_S) as ex:
            for r in ex.map(frames):
                got.append(r)
    assert (info.value.frame_index, info.value.step) == (7, "boom")
    assert isinstance(info.value.__cause__, ValueError) and "bad frame 7" in str(info.value)
    assert got == run_sequential(FakeLocalizer(), frames[:7])
    assert not mp.active_children() and not any(p.is_alive() for p in ex.processes)


def test_processes_break_interrupt_and_a_killed_worker_leave_no_child():
    loc, frames = FakeLocalizer(sleep_s=0.002), make_frames(30)
    ex = ProcessExecutor(loc, n_workers=2, result_timeout_s=TIMEOUT_S)
    for _ in ex.map(frames):  # not in a with block: map() owns the workers
        break
    assert ex.processes and not mp.active_children()
    with pytest.raises(KeyboardInterrupt):  # noqa: PT012
        with ProcessExecutor(loc, n_workers=2, result_timeout_s=TIMEOUT_S) as ex2:
            for i, _ in enumerate(ex2.map(frames)):
                if i == 3:
                    raise KeyboardInterrupt
    assert not mp.active_children()
    slow = FakeLocalizer(sleep_s=0.05)
    with pytest.raises(PipelineError) as info:  # noqa: PT012
        with ProcessExecutor(slow, n_workers=1, result_timeout_s=TIMEOUT_S) as ex3:
            ex3.submit(frames[0], timeout_s=TIMEOUT_S)
            ex3.processes[0].kill()  # the frame in it can never come back
            ex3.get()
    assert (info.value.frame_index, info.value.step) == (0, "worker")
    assert "died" in str(info.value) and not mp.active_children()


def test_processes_backpressure_bounds_frames_in_flight():
    loc, frames = FakeLocalizer(sleep_s=0.001), make_frames(12)
    with ProcessExecutor(loc, n_workers=2, max_in_flight=3, result_timeout_s=TIMEOUT_S) as ex:
        for f in frames[:3]:
            ex.submit(f, timeout_s=TIMEOUT_S)
        with pytest.raises(TimeoutError, match="backpressure"):  # nobody is consuming
            ex.submit(frames[3], timeout_s=0.3)
        assert ex.n_outstanding == 3
        outs = [ex.get()]
        for f in frames[3:]:  # each frame in needs one out
            ex.submit(f, timeout_s=TIMEOUT_S)
            assert ex.n_outstanding <= 3
            outs.append(ex.get())
        ex.end_input()
        outs.extend(ex.results())
    assert [o.index for o in outs] == list(range(12))
    assert [o.result for o in outs] == run_sequential(loc, frames)


def test_processes_reject_bad_settings_and_unpicklable_localizers():
    loc = FakeLocalizer()
    for bad in ({"n_workers": 0}, {"mp_context": "fork"}, {"n_prefetch": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ProcessExecutor(loc, **bad)
    unpicklable = FakeLocalizer()
    unpicklable.lock = threading.Lock()
    with pytest.raises(TypeError, match="pickle"):
        ProcessExecutor(unpicklable, n_workers=1).start()
    assert not mp.active_children()


def test_processes_frame_sent_to_an_already_dead_worker_fails_instead_of_hanging():
    # the race behind a flaky failure: the worker dies before its dispatcher sends the frame
    loc, frames = FakeLocalizer(sleep_s=0.001), make_frames(2)
    with pytest.raises(PipelineError) as info:  # noqa: PT012
        with ProcessExecutor(loc, n_workers=1, result_timeout_s=TIMEOUT_S) as ex:
            ex.start()
            ex.processes[0].kill()
            ex.processes[0].join(TIMEOUT_S)
            ex.submit(frames[0], timeout_s=TIMEOUT_S)
            ex.get()
    assert (info.value.frame_index, info.value.step) == (0, "worker")
    assert not mp.active_children()
