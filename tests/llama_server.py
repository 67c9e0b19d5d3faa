"""llama.cpp's own OpenAI-compatible server, started on loopback for a test or a benchmark (test helper).

``python -m llama_cpp.server`` (the ``server`` extra of llama-cpp-python; its pure-Python dependencies are
in llmforage's ``dev`` extra) serving the shipped SmolLM2-135M GGUF, the same model as the embedded
backend.  It is a real third-party server with its own idea of structured output: it refuses
``response_format`` of type ``json_schema`` (HTTP 500) and takes ``json_object`` with a ``schema``.

    with LlamaServer() as server:
        run(["--base-url", server.base_url, "--model", server.model, ...])

The server gets a free port, is waited for until ``GET /v1/models`` answers, and is stopped (SIGTERM, then
SIGKILL) on exit; its output goes to ``log_path`` for a failing test to show.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

#: the name the server is asked for (it serves one model whatever the name)
MODEL_NAME = "smollm2-135m"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class LlamaServer:
    def __init__(
        self, model_path: str | Path | None = None, n_threads: int | None = None, ready_s: float = 180.0
    ) -> None:
        if model_path is None:
            from llmforage.llm.embedded import find_smollm2_gguf

            model_path = find_smollm2_gguf()
        self.model_path = Path(model_path)
        # One thread: llama.cpp's threads spin at barriers, and on two cores shared with the test run itself
        # two of them made calls up to 30x slower (3 s became 100 s); one thread answers in 3 to 5 s.
        self.n_threads = n_threads or 1
        self.ready_s = ready_s
        self.model = MODEL_NAME
        self.port = 0
        self.base_url = ""
        self.log_path = Path(tempfile.mkstemp(prefix="llama-server-", suffix=".log")[1])
        self._proc: subprocess.Popen | None = None

    def start(self) -> LlamaServer:
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        command = [
            sys.executable, "-m", "llama_cpp.server", "--model", str(self.model_path),
            "--host", "127.0.0.1", "--port", str(self.port), "--n_threads", str(self.n_threads),
            "--n_threads_batch", str(self.n_threads), "--n_ctx", "2048",
        ]  # fmt: skip
        with self.log_path.open("wb") as log:
            self._proc = subprocess.Popen(
                command,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        deadline = time.monotonic() + self.ready_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise RuntimeError(
                    f"llama_cpp.server exited with {self._proc.returncode}:\n{self.log_tail()}"
                )
            try:
                with urllib.request.urlopen(f"{self.base_url}/models", timeout=2) as answer:
                    if answer.status == 200:
                        return self
            except OSError:
                time.sleep(0.25)
        self.stop()
        raise RuntimeError(f"llama_cpp.server did not answer within {self.ready_s:g} s:\n{self.log_tail()}")

    def stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None or proc.poll() is not None:
            return
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=15)

    def log_tail(self, lines: int = 40) -> str:
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def __enter__(self) -> LlamaServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()
