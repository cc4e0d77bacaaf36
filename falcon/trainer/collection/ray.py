"""``collector.backend=ray``: torchrl's ``RayCollector`` with K worker actors on a Ray cluster.

``collector.ray_address`` null starts a one-machine cluster (bound to
loopback only) and shuts it down when training ends; ``"auto"`` or
``"HOST:PORT"`` joins a running cluster (``ray start --head`` on one machine,
``ray start --address=HEAD:6379`` on the others), which is left running. A Ray
runtime already initialised in the process (e.g. by a test) is used as it is.

Each actor reserves ``collector.cpus_per_worker`` CPUs and no GPU: the
simulator and the policy copy run on the worker's CPUs; the learner stays in
the driver process. After each update the weights go out through torchrl's
``RayWeightSyncScheme`` (the Ray object store).

A worker that dies (node lost, OOM-killed, ``ray.kill``) surfaces as
``ray.exceptions.RayActorError``, or as an error of the weight transport,
with an actor that no longer answers; the collection then kills the remaining
actors and, before the next collection, starts K new ones from the learner's
current weights (:class:`~falcon.trainer.collection.workers.WorkerCollection`,
up to ``collector.max_worker_restarts`` times per run; past that the trainer
stops with :class:`~falcon.trainer.collection.workers.CollectorFailure` after
writing a full checkpoint that ``resume=true`` continues from).
"""

from __future__ import annotations

import logging
import os
import sys

from torchrl.collectors import Collector

from falcon.errors import FalconInputError
from falcon.trainer.build import EnvFactory, TrainingParts
from falcon.trainer.collection.workers import WorkerCollection, worker_env_factories
from falcon.trainer.config import TrainConfig

log = logging.getLogger(__name__)

#: read by every Ray process when it imports Ray: "0" puts a one-machine cluster's node address on loopback (Ray's
#: Linux default is the address of the machine's network interface)
LOOPBACK_SWITCH = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
PING_TIMEOUT = 30.0  # seconds an idle worker actor has to answer "alive?" after a collection error


def _loopback_only() -> None:
    """Makes the cluster about to start bind 127.0.0.1 (unless the user set the switch otherwise)."""
    os.environ.setdefault(LOOPBACK_SWITCH, "0")  # inherited by the raylet and every worker it starts
    if os.environ[LOOPBACK_SWITCH] == "0":
        from ray._private import ray_constants

        # this process imported Ray (torchrl.data does) before the variable was set; the node address is read here
        ray_constants.ENABLE_RAY_CLUSTER = False


def ensure_ray(address: str | None, num_cpus: int | None) -> bool:
    """Connects to the cluster at ``address``, or starts a local one (``None``); returns whether this call started Ray.

    A local cluster has no dashboard and binds its services to 127.0.0.1.
    Worker stdout/stderr stay in Ray's session logs
    (``/tmp/ray/session_latest/logs``); worker exceptions still reach the
    trainer. A Ray runtime already initialised in this process is used as it is.
    """
    import ray

    if ray.is_initialized():
        return False
    if address is None:
        _loopback_only()
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        log.info("started a local Ray cluster at %s (%s CPUs)", ray.util.get_node_ip_address(),
                 ray.cluster_resources().get("CPU"))
    else:
        ray.init(address=address, log_to_driver=False)
        log.info("joined the Ray cluster at %s (%s CPUs)", address, ray.cluster_resources().get("CPU"))
    return True


class RayCollection(WorkerCollection):
    """K ``RayCollector`` actors, each stepping ``env.num_envs / K`` sub-envs with a CPU policy copy."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        import ray

        self.worker_errors = (ray.exceptions.RayActorError,)
        c = self.cfg.collector
        self._owns_ray = ensure_ray(c.ray_address, c.ray_num_cpus)
        cpus = ray.cluster_resources().get("CPU", 0.0)
        if self.num_workers * c.cpus_per_worker > cpus:
            self.close()
            raise FalconInputError(
                f"{self.num_workers} workers x {c.cpus_per_worker} CPUs exceed the {cpus:g} CPUs of the Ray cluster; "
                "accepted: collector.num_workers x collector.cpus_per_worker <= the cluster's CPUs",
                path="training config", field="collector.num_workers")

    def _make_collector(self):
        from torchrl.collectors.distributed import RayCollector

        if not self._ray_up():
            c = self.cfg.collector
            self._owns_ray = ensure_ray(c.ray_address, c.ray_num_cpus)
        remote = {"num_cpus": self.cfg.collector.cpus_per_worker, "num_gpus": 0, "memory": None}
        return RayCollector(
            self.env_factories, self.template, frames_per_batch=self.frames_per_batch,
            total_frames=sys.maxsize,  # (torchrl 0.15's RayCollector yields nothing with total_frames=-1)
            device="cpu", sync=True, collector_class=Collector,
            collector_kwargs={"auto_register_policy_transforms": True}, remote_configs=remote)

    @staticmethod
    def _ray_up() -> bool:
        import ray

        return ray.is_initialized()

    def _a_worker_died(self) -> bool:
        import ray

        for actor in self.collector.remote_collectors:
            try:
                ray.get(actor.__ray_ready__.remote(), timeout=PING_TIMEOUT)
            except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
                return True
        return False

    def _reseed(self, seed: int) -> None:
        self.collector.set_seed(seed)
        self.collector.map_fn("reset")  # RayCollector.set_seed seeds only; a segment also starts from fresh episodes

    def worker_policies(self) -> list:
        """Each worker's policy copy, fetched from its actor (for checks)."""
        return self.collector.get_distant_attr("policy")

    def _shutdown(self) -> None:
        try:
            self.collector.shutdown()
        finally:
            self.collector = self._iterator = None

    def close(self) -> None:
        """Stops the workers, and the local Ray cluster if this collection started it."""
        super().close()
        if self._owns_ray:
            import ray

            ray.shutdown()
            self._owns_ray = False


def build(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None = None) -> RayCollection:
    """K Ray actors, each building its env with ``env_factory`` (default: ``make_env``)."""
    return RayCollection(cfg, parts.collect_policy, worker_env_factories(cfg, parts, env_factory), cfg.trainer.device)
