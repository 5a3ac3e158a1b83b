"""Which device a backend runs on, by name: a software Vulkan device (Mesa's lavapipe, named
"llvmpipe") must never pass for a GPU in a log or a benchmark.

Taichi 1.7.4 does not tell which device it picked, so this module asks the drivers itself:

- CPU: the model name in ``/proc/cpuinfo`` (else ``platform``), and the kernel threads;
- Vulkan: the Vulkan loader (``libvulkan.so.1``) through ctypes -- every physical device's
  name, type and API version -- and the device that Taichi 1.7.4's rule picks
  (``VulkanDeviceCreator::pick_physical_device``: ``TI_VISIBLE_DEVICE`` if set, else the
  highest score: a compute queue 1000, wide lines 100, integrated 500, discrete 1000, 100 per
  API minor version; the first of equal scores).  A device of type CPU is a software device;
- CUDA: the driver's name of device 0 (``libcuda.so.1``), the device Taichi's CUDA context
  uses.

The driver queries run in a child process (this file is a script with only the standard
library) with a timeout: a driver that crashes or hangs costs the name, never the run.  Any
failure gives ``Device("unknown device", "unknown", reason)``.  ``.ci/run`` uses the same
script (``python3 taichi_fpm/solver/device.py vulkan``) to see whether a Vulkan device exists.
"""
from __future__ import annotations

import ctypes
import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass

#: VkPhysicalDeviceType
_VK_TYPES = {0: "other", 1: "integrated GPU", 2: "discrete GPU", 3: "virtual GPU", 4: "CPU"}
QUERY_TIMEOUT_S = 20


@dataclass(frozen=True)
class Device:
    name: str            # "llvmpipe (LLVM 15.0.6, 256 bits)", "NVIDIA H100 80GB HBM3", ...
    kind: str            # "cpu", "gpu", "software" (a Vulkan device on the CPU), "unknown"
    detail: str = ""     # what it is ("a discrete GPU, Vulkan 1.3"), or why it is unknown

    def describe(self) -> str:
        return f"{self.name}, {self.detail}" if self.detail else self.name


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    name = line.split(":", 1)[1].strip()
                    if name:
                        return name
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_device(threads: int | None) -> Device:
    n = threads or os.cpu_count()
    return Device(cpu_model(), "cpu", f"the CPU, {n} thread{'s' if n != 1 else ''}" if n
                  else "the CPU")


def query(api: str) -> Device:
    """The device ``api`` ("vulkan", "cuda") runs on, asked in a child process."""
    try:
        r = subprocess.run([sys.executable, os.path.abspath(__file__), api],
                           capture_output=True, text=True, timeout=QUERY_TIMEOUT_S)
    except (OSError, subprocess.SubprocessError) as e:
        return Device("unknown device", "unknown", f"{api} device query failed: {e}")
    try:
        d = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        why = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
        return Device("unknown device", "unknown", f"{api} device query failed: {why}")
    if d.get("error"):
        return Device("unknown device", "unknown", d["error"])
    return Device(d["name"], d["kind"], d.get("detail", ""))


# -- the driver queries (run in the child process) --------------------------------------------
class _AppInfo(ctypes.Structure):
    _fields_ = [("sType", ctypes.c_int32), ("pNext", ctypes.c_void_p),
                ("pApplicationName", ctypes.c_char_p), ("applicationVersion", ctypes.c_uint32),
                ("pEngineName", ctypes.c_char_p), ("engineVersion", ctypes.c_uint32),
                ("apiVersion", ctypes.c_uint32)]


class _InstanceInfo(ctypes.Structure):
    _fields_ = [("sType", ctypes.c_int32), ("pNext", ctypes.c_void_p),
                ("flags", ctypes.c_uint32), ("pApplicationInfo", ctypes.POINTER(_AppInfo)),
                ("enabledLayerCount", ctypes.c_uint32), ("ppEnabledLayerNames", ctypes.c_void_p),
                ("enabledExtensionCount", ctypes.c_uint32),
                ("ppEnabledExtensionNames", ctypes.c_void_p)]


def vulkan_devices() -> list[dict]:
    """Every Vulkan physical device: name, type, API version and Taichi 1.7.4's score."""
    vk = ctypes.CDLL("libvulkan.so.1")
    app = _AppInfo(0, None, b"taichi-fpm device query", 1, b"none", 1, 1 << 22)  # Vulkan 1.0
    info = _InstanceInfo(1, None, 0, ctypes.pointer(app), 0, None, 0, None)
    inst = ctypes.c_void_p()
    res = vk.vkCreateInstance(ctypes.byref(info), None, ctypes.byref(inst))
    if res != 0:
        raise RuntimeError(f"vkCreateInstance failed (VkResult {res}): no Vulkan driver (ICD)")
    try:
        n = ctypes.c_uint32(0)
        vk.vkEnumeratePhysicalDevices(inst, ctypes.byref(n), None)
        handles = (ctypes.c_void_p * n.value)()
        vk.vkEnumeratePhysicalDevices(inst, ctypes.byref(n), handles)
        out = []
        for h in handles[:n.value]:
            # VkPhysicalDeviceProperties: apiVersion, driverVersion, vendorID, deviceID,
            # deviceType (offsets 0..16), deviceName[256] at 20; 824 bytes, a larger buffer
            props = ctypes.create_string_buffer(4096)
            vk.vkGetPhysicalDeviceProperties(ctypes.c_void_p(h), props)
            api, dtype = (int.from_bytes(props.raw[o:o + 4], "little") for o in (0, 16))
            name = props.raw[20:276].split(b"\0", 1)[0].decode("utf-8", "replace")
            feats = ctypes.create_string_buffer(1024)     # 55 VkBool32; wideLines is the 16th
            vk.vkGetPhysicalDeviceFeatures(ctypes.c_void_p(h), feats)
            wide = int.from_bytes(feats.raw[60:64], "little")
            nq = ctypes.c_uint32(0)
            vk.vkGetPhysicalDeviceQueueFamilyProperties(ctypes.c_void_p(h), ctypes.byref(nq),
                                                        None)
            fam = ctypes.create_string_buffer(24 * max(nq.value, 1))   # 6 uint32 per family
            vk.vkGetPhysicalDeviceQueueFamilyProperties(ctypes.c_void_p(h), ctypes.byref(nq),
                                                        fam)
            compute = any(int.from_bytes(fam.raw[24 * i:24 * i + 4], "little") & 0x2
                          for i in range(nq.value))
            minor = (api >> 12) & 0x3FF
            score = 1000 * compute + 100 * bool(wide) + 500 * (dtype == 1) + \
                1000 * (dtype == 2) + 100 * minor
            out.append({"name": name, "type": _VK_TYPES.get(dtype, "other"),
                        "api": f"{(api >> 22) & 0x7F}.{minor}", "score": score})
        return out
    finally:
        vk.vkDestroyInstance(inst, None)


def vulkan_pick(devices: list[dict]) -> dict:
    """The device Taichi 1.7.4 takes (``TI_VISIBLE_DEVICE``, else the first best score)."""
    if not devices:
        raise RuntimeError("the Vulkan loader found no physical device")
    vis = os.environ.get("TI_VISIBLE_DEVICE", "")
    if vis.isdigit() and int(vis) < len(devices) and devices[int(vis)]["score"]:
        return devices[int(vis)]
    best = max(d["score"] for d in devices)
    return next(d for d in devices if d["score"] == best)


def _vulkan() -> dict:
    d = vulkan_pick(vulkan_devices())
    if d["type"] == "CPU":
        return {"name": d["name"], "kind": "software",
                "detail": f"a software Vulkan {d['api']} device on the CPU, not a GPU"}
    return {"name": d["name"], "kind": "gpu", "detail": f"{d['type']}, Vulkan {d['api']}"}


def _cuda() -> dict:
    cu = ctypes.CDLL("libcuda.so.1")
    dev, buf = ctypes.c_int(), ctypes.create_string_buffer(256)
    for call, args in (("cuInit", (0,)), ("cuDeviceGet", (ctypes.byref(dev), 0)),
                       ("cuDeviceGetName", (buf, 256, dev))):
        res = getattr(cu, call)(*args)
        if res != 0:
            raise RuntimeError(f"{call} failed (CUresult {res})")
    version = ctypes.c_int()
    cu.cuDriverGetVersion(ctypes.byref(version))
    v = version.value
    return {"name": buf.value.decode("utf-8", "replace"), "kind": "gpu",
            "detail": f"GPU, CUDA device 0, driver API {v // 1000}.{v % 1000 // 10}"}


def main(argv) -> int:
    """``device.py vulkan|cuda [--text]``: one JSON line (name, kind, detail, or error), or
    with ``--text`` one sentence; exit 0 when a device was found.  ``device.py vulkan --list``:
    every Vulkan device, a JSON line each."""
    api, opts = (argv[0] if argv else ""), argv[1:]
    text = "--text" in opts
    try:
        if api == "vulkan" and "--list" in opts:
            for d in vulkan_devices():
                print(json.dumps(d))
            return 0
        d = {"vulkan": _vulkan, "cuda": _cuda}[api]()
    except KeyError:
        err = f"unknown api {api!r}: expected vulkan or cuda"
        print(err if text else json.dumps({"error": err}))
        return 2
    except (OSError, RuntimeError, AttributeError) as e:
        err = f"no {api} device: {e}"
        print(err if text else json.dumps({"error": err}))
        return 1
    print(f"{api} device: {Device(**d).describe()}" if text else json.dumps(d))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
