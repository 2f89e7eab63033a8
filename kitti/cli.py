"""One convention for every command: `--help` names the command as it is run, shows each option's
default and ends with an example; a usage error is one line on stderr and exit status 2."""
import argparse
import sys


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    pass


class CommandParser(argparse.ArgumentParser):
    def error(self, message):
        print(f"error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        sys.exit(2)


def command_parser(prog, description, example):
    """`prog` as the user types it (`python -m voxelnet_keras.train`), a description in whole
    sentences, and one example command line."""
    return CommandParser(prog=prog, description=description, epilog=f"example:\n  {example}",
                         formatter_class=_Formatter)


def fail(message):
    """A user error: one line on stderr, exit status 2 (tracebacks are for bugs)."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def shard(text):
    """argparse type of `--shard I/N`: this process takes every N-th frame from the I-th (0 <= I < N)."""
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not I/N (e.g. 0/4)") from None
    if not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"{text!r}: I must be in 0..N-1")
    return i, n


def take_shard(ids, which):
    """The frames of shard (I, N): ids[I::N], so N processes cover the split once between them."""
    i, n = which
    return list(ids)[i::n]
