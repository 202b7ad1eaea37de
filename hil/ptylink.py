"""A serial cable between two ptys: the firmware's serial side on one, `host` on the other; can be cut."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty


class PtyLink:
    """Two pseudo-terminals whose master sides a thread joins byte for byte (a null-modem cable).

    fw_path is given to the firmware (--serial), host_path to `host ... --port`. Both slave sides are
    kept open here as well, so a peer closing its end is not a hang-up for the other. cut_after(n)
    lets n more bytes pass from host to firmware and then drops everything in both directions until
    reconnect(): a cable pulled in the middle of an upload.
    """

    def __init__(self) -> None:
        self._m_fw, self._s_fw = os.openpty()
        self._m_host, self._s_host = os.openpty()
        for fd in (self._s_fw, self._s_host):
            tty.setraw(fd)
        self.fw_path = os.ttyname(self._s_fw)
        self.host_path = os.ttyname(self._s_host)
        self._budget: int | None = None
        self.cut = False
        self.bytes_to_fw = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="ptylink", daemon=True)
        self._thread.start()

    def cut_after(self, n: int) -> None:
        self._budget = n

    def reconnect(self) -> None:
        self._budget = None
        self.cut = False

    def _run(self) -> None:
        fds = [self._m_fw, self._m_host]
        while not self._stop:
            try:
                ready, _, _ = select.select(fds, [], [], 0.1)
            except OSError:
                return
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                if self.cut:
                    continue  # the cable is cut: bytes in both directions are lost
                if fd == self._m_host:
                    if self._budget is not None:
                        if len(data) >= self._budget:
                            data, self.cut = data[: self._budget], True
                        self._budget -= len(data)
                    self.bytes_to_fw += len(data)
                    self._write_all(self._m_fw, data)
                else:
                    self._write_all(self._m_host, data)

    @staticmethod
    def _write_all(fd: int, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                select.select([], [fd], [], 0.1)
                continue
            except OSError:
                return
            view = view[n:]

    def close(self) -> None:
        self._stop = True
        self._thread.join(1.0)
        for fd in (self._m_fw, self._s_fw, self._m_host, self._s_host):
            with contextlib.suppress(OSError):
                os.close(fd)
