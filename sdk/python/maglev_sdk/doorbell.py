"""The lockstep doorbell: sleep while waiting for a frame, ring the plant after
each command (docs/controllers.md, "The lockstep doorbell").

The namespace's bell is a 64-byte file of this user's in shared memory,
`/dev/shm/maglev-<uid>/<domain>.<namespace>.bell` (mode 0600; `@` for the default
iceoryx2 domain), with one 32-bit futex word per waiting side: word 0 the
plant's, word 1 the controller's. The Rust services use the same file
(`maglev_runtime::doorbell`).

A Python store is a plain store, with no fence before the poll that follows it,
so in rare cases a ring can come just before this side's sleep is armed; the
sleep then ends at its 1 ms bound instead of at once. The bell only decides
*when* a side looks for its sample, so this costs time, never correctness.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import platform
import stat

#: How long a waiting side spins before it sleeps, ns (the Rust services' value).
SPIN_NS = 50_000
#: The longest single sleep, ns.
SLEEP_NS = 1_000_000
#: The plant's word (it waits for commands) and the controller's (for frames).
PLANT, CONTROLLER = 0, 1

_LEN = 64
_FUTEX_WAIT, _FUTEX_WAKE = 0, 1
_SYS_FUTEX = {"x86_64": 202, "aarch64": 98, "riscv64": 98}.get(platform.machine())


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class DoorbellError(OSError):
    """The bell could not be opened; the message names the file and why."""


def path(domain: str | None, namespace: str) -> str:
    """The bell's path for `namespace` in the iceoryx2 `domain` (None: default)."""
    return f"/dev/shm/maglev-{os.getuid()}/{domain or '@'}.{namespace}.bell"


def _private_dir(d: str) -> None:
    try:
        os.mkdir(d, 0o700)
    except FileExistsError:
        pass
    st = os.lstat(d)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
        raise DoorbellError(f"{d}: a folder of this user's alone (mode 700) was expected")


class Doorbell:
    """An open bell."""

    def __init__(self, namespace: str, domain: str | None) -> None:
        """Opens (creating it if absent) the bell of `namespace` in `domain`."""
        if _SYS_FUTEX is None:
            raise DoorbellError(f"no futex system call number known for {platform.machine()}")
        self.path = p = path(domain, namespace)
        _private_dir(os.path.dirname(p))
        try:
            fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        except OSError as e:
            raise DoorbellError(f"the lockstep doorbell {p}: {e.strerror}") from e
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
                raise DoorbellError(f"the lockstep doorbell {p}: not a file of this user's alone")
            if st.st_size == 0:
                os.ftruncate(fd, _LEN)
            elif st.st_size != _LEN:
                raise DoorbellError(f"the lockstep doorbell {p}: {st.st_size} bytes, {_LEN} expected")
            self._mm = mmap.mmap(fd, _LEN)
        finally:
            os.close(fd)
        self._words = (ctypes.c_uint32 * (_LEN // 4)).from_buffer(self._mm)
        base = ctypes.addressof(self._words)
        self._addr = (ctypes.c_void_p(base), ctypes.c_void_p(base + 4))
        self._syscall = ctypes.CDLL(None, use_errno=True).syscall
        self._syscall.restype = ctypes.c_long
        self._ts = _Timespec(SLEEP_NS // 1_000_000_000, SLEEP_NS % 1_000_000_000)

    def arm(self, side: int) -> None:
        """About to sleep: poll once more, then `sleep` (or `disarm`)."""
        self._words[side] = 1

    def disarm(self, side: int) -> None:
        """The poll after `arm` found the sample."""
        self._words[side] = 0

    def sleep(self, side: int) -> None:
        """Sleeps while armed, at most `SLEEP_NS` (a ring ends it), then disarms."""
        self._syscall(_SYS_FUTEX, self._addr[side], _FUTEX_WAIT, 1, ctypes.byref(self._ts))
        self._words[side] = 0

    def ring(self, side: int) -> None:
        """Wakes `side` if it sleeps (after publishing what it waits for)."""
        if self._words[side] == 1:
            self._words[side] = 0
            self._syscall(_SYS_FUTEX, self._addr[side], _FUTEX_WAKE, 0x7FFFFFFF)

    def close(self) -> None:
        """Unmaps the bell (the file stays: the plant removes it)."""
        del self._words
        self._mm.close()
