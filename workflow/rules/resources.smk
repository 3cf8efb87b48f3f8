# What each job asks a scheduler for: memory from the peak resident sets measured by
# benchmarks/bench_workflow.py (40 frames of 1280x720; figures/bench_workflow.json) with at
# least 2x headroom and room for the foundation models, doubled on each retry; run time in
# minutes, for the stages whose cost grows with the clip sized by frames.max_frames (1000
# frames assumed where it is null: every sharp frame kept).
import math

MAX_FRAMES = config["frames"]["max_frames"] or 1000


def mem_mb(base):
    """Memory in MB: ``base`` on the first attempt, ``base`` x attempt after."""
    return lambda wildcards, attempt: base * attempt


def runtime(base, per_frame=0.0):
    """Wall time in minutes: ``base`` plus ``per_frame`` for each frame sfm may keep, scaled
    by the attempt."""
    return lambda wildcards, attempt: math.ceil(
        (base + per_frame * MAX_FRAMES) * attempt
    )


N_OBJECTS = max(1, sum(len(dive.objects) for dive in DIVES.values()))


def object_threads(most):
    """Threads of a per-object job: ``most``, or the local cores shared among the run's
    objects where they cannot give each ``most``. On 2 cores with 8 objects every job gets
    one thread and two objects run side by side: sfm matches and maps on one thread
    (sfm.deterministic), so a 2-thread sfm job would leave a core idle for most of its run.
    Cluster jobs (a non-local executor) keep ``most``."""

    def job_threads(wildcards):
        if not workflow.local_exec:
            return most
        try:
            cores = workflow.cores
        except WorkflowError:
            return most
        return max(1, min(most, cores // N_OBJECTS))

    return job_threads
