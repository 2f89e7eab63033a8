"""The one error type for malformed KITTI files."""


class KittiFormatError(ValueError):
    """A KITTI file is malformed. The message names the file and, for text files, the line."""

    def __init__(self, path, message, line=None):
        where = f"{path}" if line is None else f"{path}, line {line}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
