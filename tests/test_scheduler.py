"""The scheduler without a simulation: the task list, batches of a condition, balancing over
ranks, the device of each rank (a fake communicator over several hosts), the auto batch size,
the exact combination of task results, and the progress messages to rank 0 (a fake pair of
ranks). Every expected value here is exact (integers, or sums of small integers in float64)."""

import numpy as np
import pytest

from warpgran.ensemble import scheduler


@pytest.mark.parametrize("size", range(1, 9))
def test_assignment_covers_every_task_once(size):
    rng = np.random.default_rng(size)
    for n_tasks in (0, 1, 5, 8, 17, 64):
        for costs in ([1.0] * n_tasks, rng.integers(1, 5, n_tasks).astype(float).tolist()):
            got = [t for r in range(size) for t in scheduler.assign_tasks(costs, r, size)]
            assert sorted(got) == list(range(n_tasks))
        # equal costs are round robin
        assert scheduler.assign_tasks([1.0] * n_tasks, size - 1, size) == list(range(size - 1, n_tasks, size))


def test_assignment_balances_unequal_batches_within_grahams_bound():
    # a point of 4 realisations in batches of 3 makes tasks of 3 and 1: round robin put every 3 on
    # rank 0 of 2 (3/4 of the work, measured as a 1.42 speed-up on 2 CPU ranks); balanced, each
    # rank gets half
    tasks = scheduler.make_tasks([4] * 32, [3] * 32)
    costs = scheduler.task_costs(tasks, [100] * 32, [1000] * 32)
    loads = [sum(costs[t] for t in scheduler.assign_tasks(costs, r, 2)) for r in range(2)]
    assert loads[0] == loads[1] == sum(costs) / 2
    # against the optimum by brute force on small random instances: LPT's largest load is at most
    # (4/3 - 1/(3 m)) of the optimal one (Graham 1969), an exact bound: the 1e-12 only absorbs the
    # rounding of the float product (the loads are sums of small integers, exact)
    import itertools

    rng = np.random.default_rng(3)
    for _ in range(30):
        m, n = int(rng.integers(2, 4)), int(rng.integers(2, 8))
        c = rng.integers(1, 20, n).astype(float).tolist()
        lpt = max(sum(c[t] for t in scheduler.assign_tasks(c, r, m)) for r in range(m))
        best = min(max(sum(c[i] for i in range(n) if a[i] == r) for r in range(m))
                   for a in itertools.product(range(m), repeat=n))
        assert lpt <= (4 / 3 - 1 / (3 * m)) * best + 1e-12


def test_tasks_are_batches_in_realisation_order():
    tasks = scheduler.make_tasks([5, 2], [2, 4])
    assert [(t.id, t.point, t.first, t.stop) for t in tasks] == [(0, 0, 0, 2), (1, 0, 2, 4), (2, 0, 4, 5), (3, 1, 0, 2)]


class FakeComm:
    """Ranks spread over named hosts; Split_type groups ranks of one host, as COMM_TYPE_SHARED does."""

    def __init__(self, rank, hosts):
        self.rank_, self.hosts = rank, hosts

    def Get_rank(self):
        return self.rank_

    def Split_type(self, split_type, key=0):
        same = [r for r, h in enumerate(self.hosts) if h == self.hosts[self.rank_]]
        return FakeComm(same.index(self.rank_), [0] * len(same))


def test_device_per_rank_with_fake_communicator():
    hosts = ["a", "a", "a", "b", "b", "b", "b", "b"]
    local = [scheduler.local_rank(FakeComm(r, hosts), split_type="shared") for r in range(8)]
    assert local == [0, 1, 2, 0, 1, 2, 3, 4]
    assert [scheduler.device_for_rank("auto", lr, 2) for lr in local] == [f"cuda:{i}" for i in (0, 1, 0, 0, 1, 0, 1, 0)]
    assert scheduler.device_for_rank("auto", 3, 0) == "cpu"
    assert scheduler.device_for_rank("cpu", 3, 4) == "cpu"
    assert scheduler.device_for_rank("cuda:1", 0, 4) == "cuda:1"
    assert scheduler.local_rank(scheduler.SerialComm()) == 0


def test_auto_batch_rule():
    assert scheduler.auto_batch("cpu", 248, 100) == 9          # ceil(2000 / 248)
    assert scheduler.auto_batch("cpu", 5000, 100) == 1
    assert scheduler.auto_batch("cuda:0", 975, 10_000) == 1026  # ceil(1e6 / 975)
    assert scheduler.auto_batch("cuda:0", 10, 10_000) == scheduler.CUDA_MAX_BATCH
    assert scheduler.auto_batch("cuda:0", 975, 16) == 16


def test_combine_stacks_in_realisation_order_and_sums():
    tasks = scheduler.make_tasks([5], [2])
    results = {t.id: {"rows": np.arange(t.first, t.stop)[:, None] * 1.0,
                      "hist": np.full(3, t.size, dtype=np.int64),
                      "unlisted": np.zeros((t.size, 2))} for t in tasks}
    out = scheduler.combine(tasks, results, {"rows": "stack", "hist": "sum"})
    assert np.array_equal(out["rows"][0][:, 0], np.arange(5.0)) and out["rows"][1] == "stack"
    assert out["hist"][0].dtype == np.int64 and list(out["hist"][0]) == [5, 5, 5]
    assert out["unlisted"][0].shape == (5, 2)


def test_batch_sizes_share_the_auto_batch_among_a_conditions_points():
    # run.batch = 0 on the CPU: ceil(2000 / 100) = 20 realisations per batch of one point alone;
    # a condition of 4 points shares each batch, so each point gets ceil(20 / 4) = 5 per task,
    # capped by its realisations (3); an explicit run.batch is kept as it is
    from types import SimpleNamespace as NS

    def point(batch, realisations):
        return NS(cfg=NS(run=NS(batch=batch, realisations=realisations)))

    pts = [point(0, 100), point(0, 100), point(0, 100), point(0, 100), point(0, 3), point(7, 100)]
    sizes = scheduler.batch_sizes(pts, [[0, 1, 2, 3], [4], [5]], [100] * 6, "cpu")
    assert sizes == [5, 5, 5, 5, 3, 7]


class PairComm:
    """Two ranks in one process: rank 1's isend lands in a shared queue that rank 0's iprobe and
    recv read, in order."""

    def __init__(self, rank, queue):
        self.rank_, self.queue = rank, queue

    def Get_rank(self):
        return self.rank_

    def Get_size(self):
        return 2

    def isend(self, obj, dest, tag=0):
        assert dest == 0 and tag == scheduler.PROGRESS_TAG
        self.queue.append(obj)
        return type("Request", (), {"wait": lambda self: None})()

    def iprobe(self, source=None, tag=None):
        return bool(self.queue)

    def recv(self, source=None, tag=None):
        return self.queue.pop(0)


class Recorder:
    """A stand-in for rank 0's Progress: the updates it is given."""

    def __init__(self):
        self.updates = []

    def update(self, task, cycles, finished=False, resumed_from=None, tk=None):
        self.updates.append((task, cycles, finished, resumed_from, tk))


def test_messenger_carries_a_batchs_progress_to_rank_0():
    queue, seen = [], Recorder()
    root = scheduler.Messenger(PairComm(0, queue), seen)
    other = scheduler.Messenger(PairComm(1, queue), None, every=1e9)
    other.send(("cycles", (4, 5), 1, False, None, (2.5, 2)), force=True)
    other.send(("cycles", (4, 5), 2, False, None, (5.0, 2)))  # throttled: within `every` of the last
    root.send(("cycles", (0,), 3, True, None, (1.0, 1)))  # rank 0 applies its own at once
    root.poll()
    # a batch's running t_k sums count once, with its first task
    assert seen.updates == [(0, 3, True, None, (1.0, 1)), (4, 1, False, None, (2.5, 2)), (5, 1, False, None, None)]
    other.finish()
    root.finish()  # returns: rank 1 said it is done
    assert root.done_ranks == {0, 1} and not queue
