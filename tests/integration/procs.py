"""Processes seen through /proc (Linux), for the tests that kill campaigns and look for what is left."""
from pathlib import Path


def _stat_fields(stat: Path) -> list[str]:
    text = stat.read_text()
    return text[text.rindex(")") + 2:].split()  # after "pid (comm) ": state, ppid, ...


def children(pid: int) -> dict[int, str]:
    """Live (not zombie) processes whose parent is `pid`: pid -> command line."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = _stat_fields(stat)
            cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found[int(stat.parent.name)] = cmdline
    return found


def alive(pid: int) -> bool:
    try:
        return _stat_fields(Path(f"/proc/{pid}/stat"))[0] != "Z"
    except OSError:
        return False
