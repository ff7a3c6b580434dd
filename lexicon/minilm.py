"""all-MiniLM-L6-v2 for inference in numpy, and its WordPiece tokenizer through ``tokenizers``.

The sentence model needs only the encoder's forward pass, and importing ``transformers`` (or even torch,
about 1 s) costs more than the whole prediction. This module is that forward pass written out in numpy
(float32, as the model's weights): BERT embeddings (word + token type 0 + absolute position, LayerNorm),
then per layer self-attention (softmax of q k^T / sqrt(d) with padded keys masked out), output
projection + residual + LayerNorm, a GELU (erf) MLP + residual + LayerNorm. numpy has no erf: it is
Abramowitz & Stegun 7.1.26 (|error| < 5e-7 in float32). The weights are read with safetensors from the
installed package's ``model.safetensors``; the tokenizer is the package's ``tokenizer.json`` with its
stored padding and truncation (fixed 128) switched off, truncation set by the caller.
``tests/unit/test_minilm_inference.py`` holds it equal to transformers' BERT (1e-5; 1.2e-6 seen).

Training stays on transformers (:mod:`lexicon.sentence_train`); only inference uses this. tokenizers is
imported inside a function, so importing this module costs numpy only.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from vadcli.errors import PreconditionError

if TYPE_CHECKING:
    from tokenizers import Tokenizer

FloatArray32 = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class BertShape:
    """The sizes of a BERT encoder, from its ``config.json``."""

    hidden_size: int
    layers: int
    heads: int
    layer_norm_eps: float
    max_positions: int

    @property
    def head_size(self) -> int:
        return self.hidden_size // self.heads

    @classmethod
    def from_config(cls, path: Path) -> BertShape:
        """Read ``config.json``; refuse a model this forward pass does not implement."""
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            shape = cls(
                hidden_size=int(data["hidden_size"]),
                layers=int(data["num_hidden_layers"]),
                heads=int(data["num_attention_heads"]),
                layer_norm_eps=float(data["layer_norm_eps"]),
                max_positions=int(data["max_position_embeddings"]),
            )
            kind = (data.get("model_type"), data.get("hidden_act"), data.get("position_embedding_type"))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise PreconditionError(f"cannot read the encoder config {path}: {exc}") from None
        if kind != ("bert", "gelu", "absolute") or shape.hidden_size % shape.heads:
            raise PreconditionError(
                f"{path}: expected a BERT encoder with gelu and absolute positions, found {kind} "
                f"(hidden size {shape.hidden_size}, {shape.heads} heads)"
            )
        return shape


class WordPieceTokenizer:
    """Text to word-piece ids ([CLS] ... [SEP]) with the model's ``tokenizer.json``, unpadded."""

    def __init__(self, folder: Path) -> None:
        try:
            from tokenizers import Tokenizer
        except ImportError:
            raise PreconditionError("the sentence model needs the package tokenizers") from None
        self._json = (folder / "tokenizer.json").read_text(encoding="utf-8")
        self._from_str = Tokenizer.from_str
        self._plain = self._configured(None)
        self._truncating: dict[int, Tokenizer] = {}
        self._lock = threading.Lock()
        try:
            settings = json.loads((folder / "tokenizer_config.json").read_text(encoding="utf-8"))
            self.model_max_length = int(settings.get("model_max_length", 512))
        except (OSError, ValueError, TypeError):
            self.model_max_length = 512
        """The longest input the model takes, in word pieces (512 for MiniLM)."""

    def _configured(self, max_tokens: int | None) -> Tokenizer:
        tokenizer = self._from_str(self._json)
        tokenizer.no_padding()  # tokenizer.json pads every text to 128
        if max_tokens is None:
            tokenizer.no_truncation()
        else:
            # what transformers does for truncation=True, max_length=max_tokens on single texts
            tokenizer.enable_truncation(max_length=max_tokens, stride=0, strategy="longest_first")
        return tokenizer

    def token_ids(self, texts: Sequence[str], max_tokens: int | None) -> list[list[int]]:
        """Ids per text, special tokens included, cut to ``max_tokens`` (None: not cut)."""
        tokenizer = self._plain
        if max_tokens is not None:
            with self._lock:
                if max_tokens not in self._truncating:
                    self._truncating[max_tokens] = self._configured(max_tokens)
                tokenizer = self._truncating[max_tokens]
        return [encoding.ids for encoding in tokenizer.encode_batch(list(texts), add_special_tokens=True)]


def _key(layer: int, path: str) -> str:
    return f"encoder.layer.{layer}.{path}"


class MiniLMEncoder:
    """The BERT encoder's forward pass in numpy over a dict of float32 weights (safetensors names)."""

    def __init__(self, weights: dict[str, FloatArray32], shape: BertShape) -> None:
        missing = [name for name in self._required(shape) if name not in weights]
        if missing:
            raise PreconditionError(f"the encoder weights lack {missing[:3]} ({len(missing)} in all)")
        wrong = [name for name in self._required(shape) if weights[name].dtype != np.float32]
        if wrong:
            raise PreconditionError(
                f"encoder weight {wrong[0]} is {weights[wrong[0]].dtype}, expected float32"
            )
        self._weights = weights
        self.shape = shape

    @staticmethod
    def _required(shape: BertShape) -> list[str]:
        names = [
            "embeddings.word_embeddings.weight",
            "embeddings.position_embeddings.weight",
            "embeddings.token_type_embeddings.weight",
            "embeddings.LayerNorm.weight",
            "embeddings.LayerNorm.bias",
        ]
        for layer in range(shape.layers):
            for path in (
                "attention.self.query",
                "attention.self.key",
                "attention.self.value",
                "attention.output.dense",
                "attention.output.LayerNorm",
                "intermediate.dense",
                "output.dense",
                "output.LayerNorm",
            ):
                names += [_key(layer, f"{path}.weight"), _key(layer, f"{path}.bias")]
        return names

    @classmethod
    def from_folder(cls, folder: Path) -> MiniLMEncoder:
        """Read ``config.json`` and ``model.safetensors`` (no pickle) of a BERT model folder."""
        shape = BertShape.from_config(folder / "config.json")
        try:
            from safetensors.numpy import load_file
        except ImportError:
            raise PreconditionError("the sentence model needs the package safetensors") from None
        path = folder / "model.safetensors"
        try:
            weights = load_file(str(path))
        except Exception as exc:  # safetensors raises its own error types for corrupt files
            raise PreconditionError(f"cannot read the encoder weights {path}: {exc}") from None
        return cls(weights, shape)

    @property
    def layers(self) -> int:
        return self.shape.layers

    def linear_weight(self, layer: int, module_path: str) -> FloatArray32:
        """The weight (out x in) of a linear map of a layer, e.g. ``attention.self.query``."""
        return self._weights[_key(layer, f"{module_path}.weight")]

    def add_to_linear_weight(self, layer: int, module_path: str, delta: FloatArray32) -> None:
        """``weight + delta`` (float32, rounded once) into a new array."""
        name = _key(layer, f"{module_path}.weight")
        self._weights[name] = self._weights[name] + delta

    def hidden_states(
        self, input_ids: IntArray, attention_mask: IntArray, layers: Sequence[int]
    ) -> dict[int, FloatArray32]:
        """Hidden states (B, L, hidden) of ``layers`` (0 = embeddings, ``self.layers`` = last) for ids
        and a 0/1 mask, both (B, L), padding on the right."""
        w = self._weights
        shape = self.shape
        batch, length = input_ids.shape
        if length > shape.max_positions:
            raise PreconditionError(f"{length} word pieces, the encoder takes at most {shape.max_positions}")
        eps = shape.layer_norm_eps

        def linear(name: str, inputs: FloatArray32) -> FloatArray32:
            # one 2-D product (BLAS) over all tokens; a stacked 3-D product can miss BLAS in numpy
            flat = inputs.reshape(-1, inputs.shape[-1]) @ w[f"{name}.weight"].T
            flat += w[f"{name}.bias"]
            result: FloatArray32 = flat.reshape(*inputs.shape[:-1], -1)
            return result

        def norm(name: str, inputs: FloatArray32) -> FloatArray32:
            return _layer_norm(inputs, w[f"{name}.weight"], w[f"{name}.bias"], eps)

        x = w["embeddings.word_embeddings.weight"][input_ids]
        x = x + w["embeddings.token_type_embeddings.weight"][0]
        x = x + w["embeddings.position_embeddings.weight"][:length]
        x = norm("embeddings.LayerNorm", x)
        wanted = set(layers)
        out = {0: x} if 0 in wanted else {}
        # a key that is padding gets no attention: -inf before the softmax (never a whole row: [CLS])
        blocked = None if bool(attention_mask.all()) else (attention_mask == 0)[:, None, None, :]
        split = (batch, length, shape.heads, shape.head_size)
        scale = np.float32(shape.head_size**-0.5)
        for layer in range(shape.layers):
            prefix = f"encoder.layer.{layer}"
            query = _heads(linear(f"{prefix}.attention.self.query", x).reshape(split), (0, 2, 1, 3))
            key = _heads(linear(f"{prefix}.attention.self.key", x).reshape(split), (0, 2, 3, 1))
            value = _heads(linear(f"{prefix}.attention.self.value", x).reshape(split), (0, 2, 1, 3))
            scores = (query @ key) * scale
            if blocked is not None:
                scores = np.where(blocked, np.float32(-np.inf), scores)
            scores -= scores.max(axis=-1, keepdims=True)
            np.exp(scores, out=scores)
            scores /= scores.sum(axis=-1, keepdims=True)
            attended = np.asarray(  # float32 already (no copy); this tells mypy
                (scores @ value).transpose(0, 2, 1, 3).reshape(batch, length, -1), dtype=np.float32
            )
            x = norm(
                f"{prefix}.attention.output.LayerNorm",
                linear(f"{prefix}.attention.output.dense", attended) + x,
            )
            inner = _gelu(linear(f"{prefix}.intermediate.dense", x))
            x = norm(f"{prefix}.output.LayerNorm", linear(f"{prefix}.output.dense", inner) + x)
            if layer + 1 in wanted:
                out[layer + 1] = x
        return out


def _heads(x: FloatArray32, axes: tuple[int, int, int, int]) -> FloatArray32:
    """``x`` transposed to per-head matrices, made contiguous so that numpy's stacked product uses BLAS."""
    return np.ascontiguousarray(x.transpose(axes))


def _layer_norm(x: FloatArray32, weight: FloatArray32, bias: FloatArray32, eps: float) -> FloatArray32:
    """LayerNorm over the last axis (biased variance, as torch), statistics in float64."""
    wide = x.astype(np.float64)
    mean = wide.mean(axis=-1, keepdims=True)
    centred = wide - mean
    variance = (centred * centred).mean(axis=-1, keepdims=True)
    normed = (centred / np.sqrt(variance + eps)).astype(np.float32)
    result: FloatArray32 = normed * weight + bias
    return result


# Abramowitz & Stegun 7.1.26: |erf(x) - approximation| <= 1.5e-7 for x >= 0 (odd extension below 0)
_ERF_P = 0.3275911
_ERF_A = (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429)


def _erf(x: FloatArray32) -> FloatArray32:
    magnitude = np.abs(x)
    t = np.float32(1.0) / (np.float32(1.0) + np.float32(_ERF_P) * magnitude)
    a1, a2, a3, a4, a5 = (np.float32(a) for a in _ERF_A)
    polynomial = t * (a1 + t * (a2 + t * (a3 + t * (a4 + t * a5))))
    np.square(magnitude, out=magnitude)
    np.negative(magnitude, out=magnitude)
    np.exp(magnitude, out=magnitude)
    result: FloatArray32 = np.copysign(np.float32(1.0) - polynomial * magnitude, x)
    return result


def _gelu(x: FloatArray32) -> FloatArray32:
    """GELU with the error function (BERT's "gelu"), in float32."""
    result: FloatArray32 = np.float32(0.5) * x * (np.float32(1.0) + _erf(x * np.float32(0.5**0.5)))
    return result
