"""What this CPU can do fast, from its feature flags: the input to the inference-path choice (:mod:`model.path_select`).

:func:`parse_cpuinfo` reads a ``/proc/cpuinfo`` text (x86 ``flags`` / ARM ``Features`` lines) and :func:`from_flags`
a bare flags string, so the classification is testable without the hardware. :attr:`CpuCaps.kind` is one of

| kind | flags | fast bf16 matmul |
|---|---|---|
| ``amx`` | ``amx_bf16`` (Sapphire Rapids and later Xeons) | yes |
| ``avx512_bf16`` | ``avx512_bf16`` (Cooper Lake, Zen 4) | yes |
| ``avx512`` | ``avx512f`` without bf16 (Skylake-SP .. Ice Lake) | no |
| ``avx2`` | ``avx2`` + ``fma`` (Haswell and later, Zen 1-3, most NUCs and AMD boards) | no |
| ``x86`` | older x86 | no |
| ``arm_bf16`` | aarch64 with ``bf16`` (Neoverse V1/N2/V2: Graviton 3/4) | yes |
| ``arm`` | aarch64 without ``bf16`` (Raspberry Pi 5's Cortex-A76, Jetson Orin's A78AE) | no |
| ``other`` | anything else | no |

torch's own view (``torch.backends.cpu.get_cpu_capability()``) can be narrower than the hardware's (a build without
AVX-512 kernels, or ``ATEN_CPU_CAPABILITY`` set): on x86, bf16 counts as fast only when torch dispatches AVX-512 or
AMX kernels too.
"""

from __future__ import annotations

import hashlib
import platform
from dataclasses import dataclass
from pathlib import Path

#: flags that decide the inference path (kept in the machine key; the rest of the flags do not change the choice)
RELEVANT_FLAGS = ("amx_bf16", "amx_tile", "avx512_bf16", "avx512f", "avx512_vnni", "avx_vnni", "avx2", "fma",
                  "bf16", "asimd", "sve", "i8mm")
FAST_BF16_KINDS = ("amx", "avx512_bf16", "arm_bf16")


@dataclass(frozen=True)
class CpuCaps:
    """One CPU's identity and features. ``torch_capability`` is torch's dispatch level (``AVX2``, ``AVX512``,
    ``DEFAULT`` ...; empty when unknown)."""

    arch: str
    model: str
    flags: frozenset[str]
    torch_capability: str = ""

    @property
    def is_arm(self) -> bool:
        return self.arch in ("aarch64", "arm64")

    @property
    def kind(self) -> str:
        f = self.flags
        if self.is_arm:
            return "arm_bf16" if "bf16" in f else "arm"
        if self.arch not in ("x86_64", "amd64", "i686", "i386"):
            return "other"
        if "amx_bf16" in f:
            return "amx"
        if "avx512_bf16" in f:
            return "avx512_bf16"
        if "avx512f" in f:
            return "avx512"
        if "avx2" in f and "fma" in f:
            return "avx2"
        return "x86"

    @property
    def fast_bf16(self) -> bool:
        """bf16 matrix products in hardware, and (on x86) torch dispatching kernels that use them."""
        if self.kind not in FAST_BF16_KINDS:
            return False
        if self.is_arm:
            return True
        cap = self.torch_capability.upper()
        return not cap or "AVX512" in cap or "AMX" in cap

    @property
    def features(self) -> tuple[str, ...]:
        """The decision-relevant flags present, in :data:`RELEVANT_FLAGS` order."""
        return tuple(x for x in RELEVANT_FLAGS if x in self.flags)

    def describe(self) -> str:
        return (f"{self.model or 'unknown CPU'} ({self.arch}, {self.kind}; torch {self.torch_capability or '?'}; "
                f"{' '.join(self.features) or 'no relevant flags'})")

    def key(self) -> str:
        """A stable identity of this CPU for caches: model, arch, the relevant flags and torch's capability."""
        text = "|".join((self.arch, self.model, " ".join(self.features), self.torch_capability))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def as_dict(self) -> dict[str, object]:
        return {"cpu": self.model, "arch": self.arch, "kind": self.kind, "fast_bf16": self.fast_bf16,
                "features": list(self.features), "torch_capability": self.torch_capability}


def from_flags(flags: str, arch: str = "x86_64", model: str = "", torch_capability: str = "") -> CpuCaps:
    """Capabilities from a whitespace-separated flags string (a ``flags``/``Features`` line's value)."""
    return CpuCaps(arch=arch, model=model, flags=frozenset(flags.lower().split()), torch_capability=torch_capability)


def parse_cpuinfo(text: str, arch: str | None = None, torch_capability: str = "") -> CpuCaps:
    """Capabilities from a ``/proc/cpuinfo`` text (the first processor's ``flags`` or ``Features`` line; the model
    from ``model name``, or on ARM ``Model``/``CPU implementer``+``CPU part``)."""
    flags = model = implementer = part = ""
    for line in text.splitlines():
        name, sep, value = line.partition(":")
        if not sep:
            continue
        name, value = name.strip().lower(), value.strip()
        if name in ("flags", "features") and not flags:
            flags = value
        elif name == "model name" and not model:
            model = value
        elif name == "model" and not model and not value.isdigit():
            model = value  # ARM boards: "Raspberry Pi 5 Model B Rev 1.0"
        elif name == "cpu implementer" and not implementer:
            implementer = value
        elif name == "cpu part" and not part:
            part = value
    if not model and implementer:
        model = f"ARM implementer {implementer} part {part}"
    if arch is None:
        arch = "aarch64" if ("asimd" in flags.split() and not model.startswith(("Intel", "AMD"))) else "x86_64"
    return from_flags(flags, arch=arch, model=model, torch_capability=torch_capability)


def torch_capability() -> str:
    """torch's CPU dispatch level, or ``""`` when this torch does not say (imports torch)."""
    try:
        import torch

        return str(torch.backends.cpu.get_cpu_capability())
    except (ImportError, AttributeError):
        return ""


def detect(cpuinfo: str | Path = "/proc/cpuinfo") -> CpuCaps:
    """This machine's capabilities (``platform.machine()`` for the architecture; no flags where ``cpuinfo`` is
    unreadable, e.g. macOS)."""
    try:
        text = Path(cpuinfo).read_text(encoding="ascii", errors="replace")
    except OSError:
        text = ""
    return parse_cpuinfo(text, arch=platform.machine().lower() or None, torch_capability=torch_capability())
