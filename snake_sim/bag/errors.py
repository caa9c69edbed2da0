"""Exceptions of the bag tools; each CLI turns them into one clear line and a non-zero exit code."""


class BagError(Exception):
    """Base class of everything the bag tools report as an expected failure."""


class NotABagError(BagError):
    """The path is neither a rosbag2 directory nor an MCAP file."""


class CorruptBagError(BagError):
    """The file is an MCAP file but cannot be read (truncated, bad records)."""


class UnknownTypeError(BagError):
    """A message type whose definition or Python class is not installed."""
