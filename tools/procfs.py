"""What the tools read of /proc (Linux only): a process's children, its command line,
and its resident memory and open descriptors. A process that is gone, or goes while it
is read, is no error: `children_of` leaves it out, `cmdline` gives [] and `rss_and_fds`
None."""

import os


def children_of(pid):
    """The pids whose parent is `pid`."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        # The command name in parentheses may hold spaces: the fields after it are
        # the state, then the parent's pid.
        rest = stat[stat.rfind(")") + 2:].split(" ")
        if int(rest[1]) == pid:
            found.append(int(entry))
    return found


def cmdline(pid):
    """The arguments `pid` was started with (its executable first)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode(errors="replace") for a in f.read().split(b"\0")]
    except OSError:
        return []


def rss_and_fds(pid):
    """(VmRSS kB, open descriptors) of `pid`, or None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, StopIteration):
        return None
    return rss, fds
