"""Torch DDP through fastai's own support (`Learner.distrib_ctx`, HF Accelerate underneath),
for runs launched by `torchrun --nproc_per_node N -m resnet_fastai.train ...` or
`accelerate launch`: each process trains on its share of every epoch, gradients are averaged
across processes, lr_find runs on rank 0 alone, rank 0 alone writes the run folder."""
import os
from contextlib import nullcontext


def world():
    """(this process's rank, number of processes) from the launcher's environment."""
    from fastai.torch_core import num_distrib, rank_distrib
    return rank_distrib(), max(num_distrib(), 1)


def is_rank0():
    return world()[0] == 0


def start_processes():
    """Join the launcher's process group (gloo without GPUs, NCCL with them); Accelerate's shared
    state, which fastai's distrib_ctx uses later. Nothing on one process."""
    if world()[1] > 1:
        import torch
        from accelerate import PartialState
        PartialState(cpu=not torch.cuda.is_available())


def ddp(learn):
    """The context every fit_one_cycle runs in: plain on one process, DDP on several. On
    GPUs: NCCL and SyncBatchNorm (statistics over the whole batch, as on one GPU). Without GPUs:
    gloo, and BatchNorm statistics per process (PyTorch's SyncBatchNorm is GPU-only)."""
    if world()[1] == 1:
        return nullcontext(learn)
    import torch
    if torch.cuda.is_available():
        return learn.distrib_ctx()
    _broadcast_on_cpu()
    return learn.distrib_ctx(sync_bn=False, cpu=True)


def broadcast_from_rank0(value):
    """A picklable value as rank 0 has it (every process must call this)."""
    if world()[1] == 1:
        return value
    import torch.distributed as dist
    box = [value]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def on_rank0_alone(task):
    """`task()` run by rank 0 as if it were the only process (fastai's barriers and rank checks
    read WORLD_SIZE), its result handed to every process; plain on one process."""
    rank, size = world()
    if size == 1:
        return task()
    result = None
    if rank == 0:
        os.environ["WORLD_SIZE"] = "1"
        try:
            result = task()
        finally:
            os.environ["WORLD_SIZE"] = str(size)
    return broadcast_from_rank0(result)


def _broadcast_on_cpu():
    """fastai's DistributedDL shares rank 0's shuffled order through a CUDA tensor (for NCCL);
    under gloo the same broadcast runs on a CPU tensor."""
    import torch
    import torch.distributed as dist
    from fastai.distributed import DistributedDL

    def broadcast(self, t, rank):
        t = torch.LongTensor(t)
        dist.broadcast(t, rank)
        return t.tolist()

    DistributedDL._broadcast = broadcast
