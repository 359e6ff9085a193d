"""Running the softsub command line from Blender: finding the binary, `softsub check`,
and a simulation in the background that can be cancelled and resumed.

A simulation is one `softsub run` child process ([`Job`]). Its progress is read from
what the CLI writes: the `.sim` frames that land in the run's folder (a frame's file
appears only when complete). Cancel sends SIGINT, the CLI's own interrupt path: the
frame in hand finishes, its state is saved, and the process exits with 130; Resume
runs `softsub run --resume`, which continues from the last complete frame.
"""

import os
import re
import shutil
import signal
import subprocess
import time

import bpy

ADDON = __package__

#: The run's output formats: .sim for the frames and objects, PLY and USD to import.
FORMATS = "sim,pdc,ply,usd"


def preferences():
    addon = bpy.context.preferences.addons.get(ADDON)
    return addon.preferences if addon else None


def binary():
    """The softsub executable: the add-on's preference, else `softsub` on PATH."""
    prefs = preferences()
    path = bpy.path.abspath(prefs.binary) if prefs and prefs.binary else ""
    if path:
        if not os.access(path, os.X_OK):
            raise RuntimeError(f"the softsub binary in the add-on's preferences, {path}, is not an executable file")
        return path
    found = shutil.which("softsub")
    if not found:
        raise RuntimeError("softsub is not on PATH: set its path in the add-on's preferences")
    return found


def run_dir(scene_path, scene_name):
    """The run's output folder: `<SceneName>Sim/` beside the scene (the CLI's default)."""
    return os.path.join(os.path.dirname(os.path.abspath(scene_path)), f"{scene_name}Sim")


def check(scene_path):
    """`softsub check`: (exit code, its output lines: stdout then stderr)."""
    proc = subprocess.run([binary(), "check", scene_path, "--backend", "cpu"],
                          capture_output=True, text=True, timeout=600)
    lines = (proc.stdout + proc.stderr).splitlines()
    return proc.returncode, [l for l in lines if l.strip()]


def frames_done(out_dir, scene_name):
    """The highest complete frame in `out_dir` (-1: none)."""
    pattern = re.compile(re.escape(scene_name) + r"\.(\d{4,})\.sim$")
    best = -1
    try:
        names = os.listdir(out_dir)
    except OSError:
        return -1
    for n in names:
        m = pattern.match(n)
        if m:
            best = max(best, int(m.group(1)))
    return best


class Job:
    """One `softsub run` in the background."""

    def __init__(self, scene_path, scene_name, frames, backend, resume):
        self.scene_path = scene_path
        self.scene_name = scene_name
        self.frames = frames
        self.out_dir = run_dir(scene_path, scene_name)
        cmd = [binary(), "run", scene_path, "--format", FORMATS, "--backend", backend]
        cmd.append("--resume" if resume else "--overwrite")
        self.cmd = cmd
        self.log_path = os.path.join(os.path.dirname(os.path.abspath(scene_path)), f".{scene_name}.softsub-run.log")
        self.log = open(self.log_path, "w", encoding="utf-8")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.started = time.monotonic()
        self.cancelled = False
        self.returncode = None

    def poll(self):
        """(state, frames complete, total): state is running, done, cancelled or failed."""
        done = max(0, frames_done(self.out_dir, self.scene_name))
        if self.returncode is None:
            self.returncode = self.proc.poll()
            if self.returncode is not None:
                self.log.close()
        if self.returncode is None:
            return "running", done, self.frames
        if self.returncode == 0:
            return "done", done, self.frames
        if self.cancelled and self.returncode in (130, 143):
            return "cancelled", done, self.frames
        return "failed", done, self.frames

    def output(self):
        try:
            with open(self.log_path, encoding="utf-8", errors="replace") as f:
                return [l.rstrip() for l in f if l.strip()]
        except OSError:
            return []

    def cancel(self, timeout=120):
        """SIGINT (the CLI finishes the frame in hand and saves its state), then waits."""
        if self.proc.poll() is None:
            self.cancelled = True
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait()
        return self.poll()

    def wait(self):
        self.proc.wait()
        return self.poll()


#: The current job (one at a time).
JOB = None


def start(scene_path, scene_name, frames, backend, resume):
    global JOB
    if JOB is not None and JOB.poll()[0] == "running":
        raise RuntimeError("a simulation is already running: cancel it first")
    JOB = Job(scene_path, scene_name, frames, backend, resume)
    return JOB
