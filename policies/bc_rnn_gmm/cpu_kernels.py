"""BC-RNN-GMM training on one CPU thread through compiled kernels (``cpu_kernels.c``): the LSTM and the GMM head.

At the tiny preset's sizes a training step is mostly per-operation overhead: oneDNN's LSTM runs each layer's time
loop as dozens of small operations, and the head's loss is ~25 elementwise operations on ~16,000 values, each
dispatched separately (and torch's tanh / log are 3-4 ns per value on an AVX2 core, where an exp is ~1.5 ns). Here
an LSTM layer's whole forward or backward time loop is one C call (its matrix products in the BLAS ``?gemm_`` that
torch uses), the big input / weight products stay torch ``addmm`` / ``mm`` calls, and the head's elementwise part
is one call that writes the loss and its gradient with respect to the head's pre-activations at once.

Same arithmetic as ``nn.LSTM`` + :class:`.modeling_bc_rnn_gmm._GMMHeadNLL` (values and gradients agree to float
rounding: ``tests/test_cpu_kernels.py``), but not bit-identical, so a run with ``cpu_kernels=True`` trains a
different (statistically equivalent) policy from the same seed. Training only: inference keeps ``nn.LSTM``.

The C file is compiled on first use with the system C compiler (``$CC``, else ``cc``) into
``$SOFTMIMICGEN_CACHE`` (default ``~/.cache/softmimicgen``)``/kernels``; where there is no compiler or it fails,
:func:`load` returns ``None`` (with one warning) and the policy uses the torch path.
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
    source = SOURCE.read_bytes()
    suffix = ".dylib" if platform.system() == "Darwin" else ".so"
    for flags in FLAG_SETS:
        key = hashlib.sha256(source + " ".join([cc, *flags, _cpu_signature()]).encode()).hexdigest()[:16]
        out = cache_dir() / f"cpu_kernels-{key}{suffix}"
        if out.exists() and not force:
            return out
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=suffix)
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
    """The loaded library: ``lstm_forward`` / ``lstm_backward`` / ``gmm_loglik`` per dtype, with its GEMMs."""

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
            getattr(self.lib, f"smg_lstm_forward_{suf}").argtypes = [p, i, i, i, p, p, p, p, p, i]
            getattr(self.lib, f"smg_lstm_backward_{suf}").argtypes = [p, i, i, i, p, p, p, p, p, p, p, p, p]
            fn = getattr(self.lib, f"smg_gmm_loglik_{suf}")
            fn.argtypes = [i, i, i, p, p, p, scalar, p, p, p]
            fn.restype = scalar

    def supports(self, dtype: torch.dtype) -> bool:
        return dtype in self.gemm

    @staticmethod
    def _suffix(dtype: torch.dtype) -> str:
        return "f32" if dtype == torch.float32 else "f64"

    def lstm_forward(self, gates: Tensor, w_hh: Tensor, h: Tensor, c: Tensor, tanh_c: Tensor,
                     h0_zero: bool = False) -> None:
        """One layer over T steps; all tensors contiguous, layouts as in ``cpu_kernels.c``."""
        t, b, g = gates.shape
        getattr(self.lib, f"smg_lstm_forward_{self._suffix(gates.dtype)}")(
            self.gemm[gates.dtype], t, b, g // 4, gates.data_ptr(), w_hh.data_ptr(), h.data_ptr(), c.data_ptr(),
            tanh_c.data_ptr(), int(h0_zero))

    def lstm_backward(self, acts: Tensor, c: Tensor, tanh_c: Tensor, w_hh: Tensor, dh_out: Tensor,
                      dgates: Tensor, dh_rec: Tensor, dc_rec: Tensor, dbias: Tensor) -> None:
        """One layer's backward; ``dh_rec`` / ``dc_rec`` / ``dbias`` zero on entry."""
        t, b, g = acts.shape
        getattr(self.lib, f"smg_lstm_backward_{self._suffix(acts.dtype)}")(
            self.gemm[acts.dtype], t, b, g // 4, acts.data_ptr(), c.data_ptr(), tanh_c.data_ptr(), w_hh.data_ptr(),
            dh_out.data_ptr(), dgates.data_ptr(), dh_rec.data_ptr(), dc_rec.data_ptr(), dbias.data_ptr())

    def gmm_loglik(self, pre: Tensor, actions: Tensor, valid: Tensor, num_modes: int, min_std: float,
                   d_pre: Tensor) -> tuple[float, float]:
        """(sum of valid-weighted log-likelihoods, sum of every std); fills ``d_pre`` with the sum's gradient."""
        n, a = actions.shape
        dtype = pre.dtype
        scratch = torch.empty(4 * num_modes * a, dtype=dtype)
        std_sum = torch.empty(1, dtype=dtype)
        total = getattr(self.lib, f"smg_gmm_loglik_{self._suffix(dtype)}")(
            n, num_modes, a, pre.data_ptr(), actions.data_ptr(), valid.data_ptr(), min_std, d_pre.data_ptr(),
            std_sum.data_ptr(), scratch.data_ptr())
        return float(total), float(std_sum)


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
    """

    @staticmethod
    def forward(ctx, x, num_layers, *weights):
        kernels = load()
        t, b, _ = x.shape
        saved, inp = [], x
        for layer in range(num_layers):
            w_ih, w_hh, b_ih, b_hh = weights[4 * layer : 4 * layer + 4]
            hdim = w_hh.shape[1]
            gates = torch.addmm(b_ih + b_hh, inp.reshape(t * b, -1), w_ih.t()).reshape(t, b, 4 * hdim)
            h, c = x.new_zeros(2, t + 1, b, hdim)  # h[0] = c[0] = 0; the kernel writes the rest
            tanh_c = x.new_empty(t, b, hdim)
            kernels.lstm_forward(gates, w_hh.contiguous(), h, c, tanh_c, h0_zero=True)
            saved += [inp, gates, h, c, tanh_c]
            inp = h[1:]
        ctx.save_for_backward(*saved, *weights)
        ctx.num_layers = num_layers
        return inp

    @staticmethod
    def backward(ctx, d_out):
        kernels = load()
        num_layers = ctx.num_layers
        tensors = ctx.saved_tensors
        per_layer, weights = tensors[: 5 * num_layers], tensors[5 * num_layers :]
        grads: list[Tensor | None] = [None] * (4 * num_layers)
        d_h = d_out.contiguous()
        d_x = None
        for layer in reversed(range(num_layers)):
            inp, acts, h, c, tanh_c = per_layer[5 * layer : 5 * layer + 5]
            w_ih, w_hh = weights[4 * layer], weights[4 * layer + 1].contiguous()
            t, b, g = acts.shape
            dgates = torch.empty_like(acts)
            scratch = acts.new_zeros(2 * b * (g // 4) + g)  # dh_rec, dc_rec (B, H) and the bias gradient (G)
            dh_rec, dc_rec, d_bias = scratch.split([b * (g // 4), b * (g // 4), g])
            kernels.lstm_backward(acts, c, tanh_c, w_hh, d_h, dgates, dh_rec, dc_rec, d_bias)
            d_g = dgates.reshape(t * b, g)
            # h[0] = 0: its rows add nothing to dW_hh, so the product runs over steps 1..T-1 only
            d_w_hh = d_g[b:].t() @ h[1:t].reshape((t - 1) * b, -1) if t > 1 else torch.zeros_like(w_hh)
            grads[4 * layer : 4 * layer + 4] = [d_g.t() @ inp.reshape(t * b, -1), d_w_hh, d_bias, d_bias.clone()]
            if layer > 0 or ctx.needs_input_grad[0]:
                d_h = (d_g @ w_ih).reshape(t, b, -1)
                if layer == 0:
                    d_x = d_h
        return (d_x, None, *grads)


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
    """:class:`.modeling_bc_rnn_gmm._GMMHeadNLL` with its elementwise part in one kernel call (same inputs and
    outputs). The kernel returns the loss's gradient with respect to the head's pre-activations at once, so the
    backward pass is three matrix products."""

    @staticmethod
    def forward(ctx, hidden, w_mean, b_mean, w_scale, b_scale, w_logit, b_logit, actions, valid, num_modes, min_std):
        weight = torch.cat([w_mean, w_scale, w_logit])
        bias = torch.cat([b_mean, b_scale, b_logit])
        pre = torch.addmm(bias, hidden, weight.t())
        d_pre = torch.empty_like(pre)
        actions = actions.contiguous()
        valid = valid.contiguous()
        total, std_sum = load().gmm_loglik(pre, actions, valid, num_modes, min_std, d_pre)
        denom = max(float(valid.sum()), 1.0)
        d_pre.mul_(-1.0 / denom)
        ctx.save_for_backward(hidden, weight, d_pre)
        ctx.split = (w_mean.shape[0], w_scale.shape[0], w_logit.shape[0])
        loss = hidden.new_tensor(-total / denom)
        std_mean = hidden.new_tensor(std_sum / (actions.shape[0] * num_modes * actions.shape[1]))
        ctx.mark_non_differentiable(std_mean)
        return loss, std_mean

    @staticmethod
    def backward(ctx, grad_loss, _grad_std):
        hidden, weight, d_pre = ctx.saved_tensors
        d_pre = d_pre * grad_loss
        d_hidden = d_pre @ weight if ctx.needs_input_grad[0] else None
        dw_m, dw_s, dw_l = (d_pre.t() @ hidden).split(ctx.split)
        db_m, db_s, db_l = d_pre.sum(0).split(ctx.split)
        return d_hidden, dw_m, db_m, dw_s, db_s, dw_l, db_l, None, None, None, None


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
