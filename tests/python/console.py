"""A child process driven on a pipe as a user types at its console (MAVProxy without a GUI):
its output read line by line on a thread, echoed and kept; every wait has a deadline.

Shared by tests/python/gcs/mavproxy_wp.py and tests/python/readme/ground_station.py (each puts
tests/python on sys.path first).
"""
import queue
import subprocess
import threading
import time


class Console:
    def __init__(self, args, name="mavproxy", **popen):
        self.name = name
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1, **popen)
        self.lines = queue.Queue()
        self.seen = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def stop(self):
        """`exit` and end of input, then killed after 10 s; True when it had to be killed."""
        if self.proc.poll() is not None:
            return False
        try:
            self.proc.stdin.write("exit\n")
            self.proc.stdin.close()  # MAVProxy ends on exit + end of input
        except OSError:
            pass
        try:
            self.proc.wait(10)
            return False
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return True

    def expect(self, found, timeout):
        """The first output line for which found(line) holds within TIMEOUT s, else None."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.time()))
            except queue.Empty:
                break
            self.seen.append(line)
            print(f"{self.name}|", line, flush=True)
            if found(line):
                return line
        return None

    def send(self, cmd):
        print(f"{self.name}<", cmd, flush=True)
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
