"""BC-RNN-GMM training on one CPU thread through compiled kernels (``cpu_kernels.c``): the LSTM and the GMM head.

At the tiny preset's sizes (batch 32 x 10 steps, 2 x 64 units, 5 modes) a training step is mostly per-operation
overhead: oneDNN's LSTM runs each layer's time loop as dozens of small operations, and the head's loss is ~25
elementwise operations on ~16,000 values, each dispatched separately (and torch's tanh / log cost 3-4 ns per value
on an AVX2 core, where an exp is ~1.5 ns). Here the whole LSTM stack's forward, its backward, the head + masked NLL
forward and its backward are one C call each: every matrix product goes to the BLAS ``?gemm_`` torch itself uses
(scipy's where torch does not export one), the transcendental functions are branch-free polynomials the compiler
vectorises, and the head's forward writes the loss's gradient with respect to its pre-activations at once.

Same arithmetic as ``nn.LSTM`` + :class:`.modeling_bc_rnn_gmm._GMMHeadNLL` (values and gradients agree to float
rounding: ``tests/test_cpu_kernels.py``), but not bit-identical, so a run with ``cpu_kernels=True`` trains a
different (statistically equivalent) policy from the same seed. Training only: inference keeps ``nn.LSTM``, and
checkpoints are the same files.

The C file is compiled on first use with the system C compiler (``$CC``, else ``cc``; ~1 s) into
``$SOFTMIMICGEN_CACHE`` (default ``~/.cache/softmimicgen``)``/kernels``; where there is no compiler, the cache is not
writable or the build fails, :func:`load` returns ``None`` (with one warning) and the policy uses torch's path.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import torch
from torch import Tensor, nn

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("cpu_kernels.c")
#: the head kernel keeps one row's per-mode values on the stack
MAX_MODES = 64
#: compiler flags, tried in order (``-march=native`` first: the library is built on, and for, this machine). No
#: ``-ffast-math``: linking with it switches the whole process to flush-to-zero; ``-fno-trapping-math`` is what lets
#: the compiler vectorise the branch-free exp / log (comparisons may not trap).
FLAG_SETS = (["-O3", "-march=native", "-fno-trapping-math", "-fno-math-errno"],
             ["-O3", "-fno-trapping-math", "-fno-math-errno"], ["-O2"])


def cache_dir() -> Path:
    return Path(os.environ.get("SOFTMIMICGEN_CACHE", Path.home() / ".cache" / "softmimicgen")) / "kernels"


def _cpu_signature() -> str:
    """What ``-march=native`` depends on: the machine and, on Linux, the CPU's feature flags."""
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = line
                break
    except OSError:
        pass
    return f"{platform.machine()} {flags}"


def build(force: bool = False) -> Path | None:
    """Compile ``cpu_kernels.c`` into the cache (once per source / CPU); returns the library path or ``None``."""
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        log.warning("cpu_kernels: no C compiler (%s) found; using torch's LSTM and GMM ops", cc)
        return None
    try:
        source = SOURCE.read_bytes()
    except OSError as exc:
        log.warning("cpu_kernels: cannot read %s (%s); using torch's LSTM and GMM ops", SOURCE, exc)
        return None
    suffix = ".dylib" if platform.system() == "Darwin" else ".so"
    for flags in FLAG_SETS:
        key = hashlib.sha256(source + " ".join([cc, *flags, _cpu_signature()]).encode()).hexdigest()[:16]
        out = cache_dir() / f"cpu_kernels-{key}{suffix}"
        if out.exists() and not force:
            return out
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=suffix)
        except OSError as exc:
            log.warning("cpu_kernels: cannot write %s (%s; set SOFTMIMICGEN_CACHE to a writable folder); using "
                        "torch's LSTM and GMM ops", out.parent, exc)
            return None
        os.close(fd)
        cmd = [cc, *flags, "-fPIC", "-shared", "-o", tmp, str(SOURCE), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            if proc.returncode == 0:
                os.replace(tmp, out)  # atomic: a concurrent build or a crash never leaves a half-written library
                return out
            log.debug("cpu_kernels: %s failed: %s", " ".join(cmd), proc.stderr.strip())
        except (OSError, subprocess.TimeoutExpired) as exc:
            log.debug("cpu_kernels: %s failed: %s", " ".join(cmd), exc)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    log.warning("cpu_kernels: compiling %s failed; using torch's LSTM and GMM ops", SOURCE.name)
    return None


def _torch_gemm(name: str) -> int | None:
    """Address of the Fortran BLAS ``name`` (``sgemm_`` / ``dgemm_``) inside torch's CPU library, if exported."""
    lib_dir = Path(torch.__file__).parent / "lib"
    for lib in ("libtorch_cpu.so", "libtorch_cpu.dylib"):
        path = lib_dir / lib
        if path.exists():
            try:
                return ctypes.cast(getattr(ctypes.CDLL(str(path)), name), ctypes.c_void_p).value
            except (OSError, AttributeError):
                return None
    return None


def _scipy_gemm(name: str) -> int | None:
    """Address of scipy's Cython BLAS ``sgemm`` / ``dgemm`` (the same Fortran calling convention)."""
    try:
        from scipy.linalg import cython_blas
    except ImportError:
        return None
    capsule = cython_blas.__pyx_capi__.get(name.rstrip("_"))
    if capsule is None:
        return None
    get_name = ctypes.pythonapi.PyCapsule_GetName
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_ptr = ctypes.pythonapi.PyCapsule_GetPointer
    get_ptr.restype, get_ptr.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return get_ptr(capsule, get_name(capsule))


class Kernels:
    """The loaded library: the LSTM stack and GMM head forward / backward per dtype, with its BLAS gemm."""

    def __init__(self, path: Path):
        self.path = path
        self.lib = ctypes.CDLL(str(path))
        p, i = ctypes.c_void_p, ctypes.c_int
        self.gemm: dict[torch.dtype, int] = {}
        for dtype, suf, blas, scalar in ((torch.float32, "f32", "sgemm_", ctypes.c_float),
                                        (torch.float64, "f64", "dgemm_", ctypes.c_double)):
            addr = _torch_gemm(blas) or _scipy_gemm(blas)
            if addr is None:
                continue
            self.gemm[dtype] = addr
            getattr(self.lib, f"smg_lstm_layer_work_{suf}").argtypes = [i, i, i]
            getattr(self.lib, f"smg_lstm_layer_work_{suf}").restype = ctypes.c_size_t
            getattr(self.lib, f"smg_lstm_stack_forward_{suf}").argtypes = [p, i, i, i, i, i, p, p, p, p, p, p]
            getattr(self.lib, f"smg_lstm_stack_backward_{suf}").argtypes = [p, i, i, i, i, i, p, p, p, p, p, p, p,
                                                                             p, p, p, p]
            getattr(self.lib, f"smg_gmm_head_forward_{suf}").argtypes = [p, i, i, i, i, p, p, p, p, p, p, p, p, p,
                                                                          scalar, p, p, p, p]
            getattr(self.lib, f"smg_gmm_head_backward_{suf}").argtypes = [p, i, i, i, i, scalar, p, p, p, p, p, p,
                                                                           p, p, p, p, p, p]

    def supports(self, dtype: torch.dtype) -> bool:
        return dtype in self.gemm

    @staticmethod
    def _suffix(dtype: torch.dtype) -> str:
        return "f32" if dtype == torch.float32 else "f64"

    def layer_work(self, dtype: torch.dtype, t: int, b: int, h: int) -> int:
        """Values of one layer's forward work buffer (gates, h, c, tanh(c))."""
        return int(getattr(self.lib, f"smg_lstm_layer_work_{self._suffix(dtype)}")(t, b, h))

    def lstm_stack_forward(self, x: Tensor, w_ih: list[Tensor], w_hh: list[Tensor], b_ih: list[Tensor],
                           b_hh: list[Tensor], work: Tensor) -> None:
        """All layers forward from a zero state (x (T, B, I0) time-major, contiguous weights); fills ``work``."""
        t, b, i0 = x.shape
        getattr(self.lib, f"smg_lstm_stack_forward_{self._suffix(x.dtype)}")(
            self.gemm[x.dtype], len(w_ih), t, b, i0, w_hh[0].shape[1], x.data_ptr(), _pointers(w_ih),
            _pointers(w_hh), _pointers(b_ih), _pointers(b_hh), work.data_ptr())

    def lstm_stack_backward(self, x: Tensor, w_ih: list[Tensor], w_hh: list[Tensor], work: Tensor, dh_top: Tensor,
                            dw_ih: list[Tensor], dw_hh: list[Tensor], db_ih: list[Tensor], db_hh: list[Tensor],
                            dx: Tensor | None, scratch: Tensor) -> None:
        """All layers backward: fills the weight gradients and ``dx`` (unless None)."""
        t, b, i0 = x.shape
        getattr(self.lib, f"smg_lstm_stack_backward_{self._suffix(x.dtype)}")(
            self.gemm[x.dtype], len(w_ih), t, b, i0, w_hh[0].shape[1], x.data_ptr(), _pointers(w_ih),
            _pointers(w_hh), work.data_ptr(), dh_top.data_ptr(), _pointers(dw_ih), _pointers(dw_hh),
            _pointers(db_ih), _pointers(db_hh), None if dx is None else dx.data_ptr(), scratch.data_ptr())

    def gmm_head_forward(self, hidden: Tensor, weights: list[Tensor], actions: Tensor, valid: Tensor,
                         num_modes: int, min_std: float, pre: Tensor, d_pre: Tensor, out: Tensor,
                         scratch: Tensor) -> None:
        """Head + masked mean NLL (``weights``: w_mean, b_mean, w_scale, b_scale, w_logit, b_logit, contiguous)."""
        n, d = hidden.shape
        getattr(self.lib, f"smg_gmm_head_forward_{self._suffix(hidden.dtype)}")(
            self.gemm[hidden.dtype], n, d, num_modes, actions.shape[1], hidden.data_ptr(),
            *(w.data_ptr() for w in weights), actions.data_ptr(), valid.data_ptr(), min_std, pre.data_ptr(),
            d_pre.data_ptr(), out.data_ptr(), scratch.data_ptr())

    def gmm_head_backward(self, grad: float, d_pre: Tensor, hidden: Tensor, w_mean: Tensor, w_scale: Tensor,
                          w_logit: Tensor, d_hidden: Tensor | None, grads: list[Tensor]) -> None:
        """Fills ``grads`` (dw_mean, db_mean, dw_scale, db_scale, dw_logit, db_logit) and ``d_hidden``."""
        n, d = hidden.shape
        num_modes = w_logit.shape[0]
        getattr(self.lib, f"smg_gmm_head_backward_{self._suffix(hidden.dtype)}")(
            self.gemm[hidden.dtype], n, d, num_modes, w_mean.shape[0] // num_modes, grad, d_pre.data_ptr(),
            hidden.data_ptr(), w_mean.data_ptr(), w_scale.data_ptr(), w_logit.data_ptr(),
            None if d_hidden is None else d_hidden.data_ptr(), *(g.data_ptr() for g in grads))


def _pointers(tensors: list[Tensor]) -> ctypes.Array:
    return (ctypes.c_void_p * len(tensors))(*(t.data_ptr() for t in tensors))


@lru_cache(maxsize=1)
def load() -> Kernels | None:
    """The compiled kernels (built on first call), or ``None`` where they cannot be built or loaded here."""
    path = build()
    if path is None:
        return None
    try:
        kernels = Kernels(path)
    except OSError as exc:
        log.warning("cpu_kernels: loading %s failed (%s); using torch's LSTM and GMM ops", path, exc)
        return None
    if not kernels.gemm:
        log.warning("cpu_kernels: no BLAS gemm found (torch / scipy); using torch's LSTM and GMM ops")
        return None
    log.info("cpu_kernels: training the LSTM and the GMM loss through %s", path)
    return kernels


def lstm_applies(rnn: nn.LSTM, x: Tensor) -> bool:
    """Whether :func:`lstm_sequence` can run this LSTM on ``x``: CPU, float32/64, batch-first, one direction, no
    projection, biases, no dropout while training, and the kernels load here."""
    if x.device.type != "cpu" or not (rnn.batch_first and rnn.bias) or rnn.bidirectional or rnn.proj_size:
        return False
    if rnn.dropout > 0 and rnn.training and rnn.num_layers > 1:
        return False
    kernels = load()
    return kernels is not None and kernels.supports(x.dtype) and all(p.dtype == x.dtype for p in rnn.parameters())


class _LSTMSequence(torch.autograd.Function):
    """Multi-layer LSTM over a whole sequence from a zero state, time-major: x (T, B, I) -> top layer's h (T, B, H).

    Inputs after ``x``: ``num_layers`` then per layer (weight_ih, weight_hh, bias_ih, bias_hh) as in ``nn.LSTM``.
    Forward and backward are one kernel call each (every layer, every matrix product); the gradients come back as
    views of one buffer.
    """

    @staticmethod
    def forward(ctx, x, num_layers, *weights):
        kernels = load()
        t, b, _ = x.shape
        w = [weights[k].contiguous() for k in range(4 * num_layers)]
        w_ih, w_hh, b_ih, b_hh = w[0::4], w[1::4], w[2::4], w[3::4]
        hdim = w_hh[0].shape[1]
        layer = kernels.layer_work(x.dtype, t, b, hdim)
        work = x.new_empty(num_layers * layer)
        x = x.contiguous()
        kernels.lstm_stack_forward(x, w_ih, w_hh, b_ih, b_hh, work)
        ctx.save_for_backward(x, work, *w_ih, *w_hh)
        ctx.num_layers = num_layers
        top = (num_layers - 1) * layer + t * b * 4 * hdim + b * hdim  # the top layer's h[1]
        return work[top : top + t * b * hdim].view(t, b, hdim)

    @staticmethod
    def backward(ctx, d_out):
        kernels = load()
        num_layers = ctx.num_layers
        x, work, *w = ctx.saved_tensors
        w_ih, w_hh = w[:num_layers], w[num_layers:]
        t, b, i0 = x.shape
        hdim = w_hh[0].shape[1]
        g = 4 * hdim
        sizes = []
        for layer in range(num_layers):
            sizes += [g * w_ih[layer].shape[1], g * hdim, g, g]
        need_dx = ctx.needs_input_grad[0]
        grads = x.new_empty(sum(sizes) + (t * b * i0 if need_dx else 0)).split(
            sizes + ([t * b * i0] if need_dx else []))
        shaped = []
        for layer in range(num_layers):
            dwi, dwh, dbi, dbh = grads[4 * layer : 4 * layer + 4]
            shaped += [dwi.view(g, -1), dwh.view(g, hdim), dbi, dbh]
        d_x = grads[-1].view(t, b, i0) if need_dx else None
        scratch = x.new_empty(t * b * (g + hdim) + 2 * b * hdim)
        kernels.lstm_stack_backward(x, w_ih, w_hh, work, d_out.contiguous(), shaped[0::4], shaped[1::4],
                                    shaped[2::4], shaped[3::4], d_x, scratch)
        return (d_x, None, *shaped)


def lstm_time_major(rnn: nn.LSTM, x: Tensor) -> Tensor:
    """The top layer's output of ``rnn`` on a batch-first ``x`` (B, T, I) from a zero state, through the kernels
    (see :func:`lstm_applies`), **time-major**: (T, B, H) (``rnn(x)[0].transpose(0, 1)``; the row order a
    per-step loss can use as it is)."""
    weights = []
    for layer in range(rnn.num_layers):
        weights += [getattr(rnn, f"{name}_l{layer}") for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
    return _LSTMSequence.apply(x.transpose(0, 1).contiguous(), rnn.num_layers, *weights)


def lstm_sequence(rnn: nn.LSTM, x: Tensor) -> Tensor:
    """``rnn(x)[0]`` for a batch-first ``x`` (B, T, I) from a zero state through the kernels: (B, T, H)."""
    return lstm_time_major(rnn, x).transpose(0, 1)


class _GMMHeadNLLKernel(torch.autograd.Function):
    """:class:`.modeling_bc_rnn_gmm._GMMHeadNLL` as two kernel calls (same inputs and outputs): the forward writes
    the loss and its gradient with respect to the head's pre-activations at once, the backward is the three matrix
    products of a linear layer."""

    @staticmethod
    def forward(ctx, hidden, w_mean, b_mean, w_scale, b_scale, w_logit, b_logit, actions, valid, num_modes, min_std):
        kernels = load()
        n = hidden.shape[0]
        ka = w_mean.shape[0]
        width = 2 * ka + num_modes
        hidden = hidden.contiguous()
        weights = [t.contiguous() for t in (w_mean, b_mean, w_scale, b_scale, w_logit, b_logit)]
        pre, d_pre, out, scratch = hidden.new_empty(2 * n * width + 2 + 4 * ka).split([n * width, n * width, 2,
                                                                                       4 * ka])
        kernels.gmm_head_forward(hidden, weights, actions.contiguous(), valid.contiguous(), num_modes, min_std,
                                 pre, d_pre, out, scratch)
        ctx.save_for_backward(hidden, weights[0], weights[2], weights[4], d_pre)
        loss, std_mean = out[0].clone(), out[1].clone()
        ctx.mark_non_differentiable(std_mean)
        return loss, std_mean

    @staticmethod
    def backward(ctx, grad_loss, _grad_std):
        hidden, w_mean, w_scale, w_logit, d_pre = ctx.saved_tensors
        n, d = hidden.shape
        ka, k = w_mean.shape[0], w_logit.shape[0]
        sizes = [ka * d, ka, ka * d, ka, k * d, k] + ([n * d] if ctx.needs_input_grad[0] else [])
        parts = hidden.new_empty(sum(sizes)).split(sizes)
        grads = [parts[0].view(ka, d), parts[1], parts[2].view(ka, d), parts[3], parts[4].view(k, d), parts[5]]
        d_hidden = parts[6].view(n, d) if ctx.needs_input_grad[0] else None
        load().gmm_head_backward(float(grad_loss), d_pre, hidden, w_mean, w_scale, w_logit, d_hidden, grads)
        return d_hidden, *grads, None, None, None, None


def head_applies(hidden: Tensor, num_modes: int) -> bool:
    """Whether :func:`gmm_head_nll` can run on ``hidden``: CPU, float32/64, at most :data:`MAX_MODES` modes, and the
    kernels load here."""
    if hidden.device.type != "cpu" or num_modes > MAX_MODES:
        return False
    kernels = load()
    return kernels is not None and kernels.supports(hidden.dtype)


def gmm_head_nll(head: nn.Module, hidden: Tensor, actions: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`.modeling_bc_rnn_gmm.gmm_head_nll` through the kernel: (masked mean NLL in nats, mean std)."""
    d, a = hidden.shape[-1], actions.shape[-1]
    return _GMMHeadNLLKernel.apply(hidden.reshape(-1, d).contiguous(), head.means.weight, head.means.bias,
                                   head.scales.weight, head.scales.bias, head.logits.weight, head.logits.bias,
                                   actions.reshape(-1, a).to(hidden.dtype), valid.reshape(-1).to(hidden.dtype),
                                   head.num_modes, head.min_std)
