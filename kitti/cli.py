"""One convention for every command: `--help` names the command as it is run, shows each option's
default and ends with an example; a usage error is one line on stderr and exit status 2."""
import argparse
import sys


# what `--precision auto` means, said once for every command's help (the rule: kitti.hardware)
PRECISION_AUTO = ("auto: bf16 on a GPU that has it, fp16 with loss scaling on an older one; on a CPU bf16 where it "
                  "computes bf16 natively (AMX, AVX-512 BF16), else fp32")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Each option's default after its help, once: not where the help already says it, nor for a
    required option, a flag, or an option without one."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (action.required or action.default is None or action.default is False or action.default == argparse.SUPPRESS
                or "default" in text or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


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


def _number(kind, low, high, what):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not (low is None or value >= low) or not (high is None or value <= high):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {what}")
        return value
    parse.__name__ = what         # argparse names the type in its messages
    return parse


positive_int = _number(int, 1, None, "at least 1")                  # epochs, batch sizes, repeats, frames
count = _number(int, 0, None, "0 or more")                          # counts where 0 means none or off
probability = _number(float, 0.0, 1.0, "in [0, 1]")               # score thresholds
positive_float = _number(float, 0.0, None, "a positive number")   # darkness gamma
random_seed = _number(int, 0, 2**32 - 1, "in 0..2**32-1")             # numpy's and torch's seed range


def _can_be_made(path):
    """Refuse a path below a file: nothing can be made there (its nearest existing parent must be a folder)."""
    above = next(parent for parent in path.absolute().parents if parent.exists())
    if not above.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {above} is a file, so nothing can be written below it")


def out_folder(text):
    """argparse type of an --out folder: a path that is not an existing file, nor below one."""
    from pathlib import Path
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file; --out names a folder (new or existing)")
    _can_be_made(Path(text))
    return text


def out_file(text):
    """argparse type of a file to write (--json): a path that is not a folder, nor below a file."""
    from pathlib import Path
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; name the file to write")
    _can_be_made(Path(text))
    return text
