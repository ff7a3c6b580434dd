"""all-MiniLM-L6-v2 for inference in plain torch, and its WordPiece tokenizer through ``tokenizers``.

The sentence model needs only the encoder's forward pass, and ``transformers`` costs more to import and
to build a model than the whole prediction (about 2.5 s of a cold ``vad vad``). This module is that
forward pass written out: BERT embeddings (word + token type 0 + absolute position, LayerNorm), then
per layer self-attention (``scaled_dot_product_attention`` with the padding mask, as transformers'
default ``sdpa`` attention calls it), output projection + residual + LayerNorm, a GELU (erf) MLP +
residual + LayerNorm. The weights are read with safetensors from the installed package's
``model.safetensors``; the tokenizer is the package's ``tokenizer.json`` with its stored padding and
truncation (fixed 128) switched off, truncation set by the caller. It follows transformers' BERT
operation for operation, and ``tests/unit/test_minilm_inference.py`` holds the two equal.

Training stays on transformers (:mod:`lexicon.sentence_train`); only inference uses this. torch and
tokenizers are imported inside functions, so importing this module is cheap.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vadcli.errors import PreconditionError

if TYPE_CHECKING:
    import torch
    from tokenizers import Tokenizer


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
    """The BERT encoder's forward pass over a dict of float32 weights (safetensors names)."""

    def __init__(self, weights: dict[str, torch.Tensor], shape: BertShape) -> None:
        missing = [name for name in self._required(shape) if name not in weights]
        if missing:
            raise PreconditionError(f"the encoder weights lack {missing[:3]} ({len(missing)} in all)")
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
            from safetensors.torch import load_file
        except ImportError:
            raise PreconditionError("the sentence model needs the packages torch and safetensors") from None
        path = folder / "model.safetensors"
        try:
            weights = load_file(str(path))
        except Exception as exc:  # safetensors raises its own error types for corrupt files
            raise PreconditionError(f"cannot read the encoder weights {path}: {exc}") from None
        return cls(weights, shape)

    @property
    def layers(self) -> int:
        return self.shape.layers

    def linear_weight(self, layer: int, module_path: str) -> torch.Tensor:
        """The weight (out x in) of a linear map of a layer, e.g. ``attention.self.query``."""
        return self._weights[_key(layer, f"{module_path}.weight")]

    def add_to_linear_weight(self, layer: int, module_path: str, delta: torch.Tensor) -> None:
        """``weight + delta`` into a new tensor: writing in place into the weights, which safetensors
        maps from the file, costs a copy-on-write page fault per page (10x slower here)."""
        name = _key(layer, f"{module_path}.weight")
        self._weights[name] = self._weights[name] + delta

    def hidden_states(
        self, input_ids: torch.Tensor, attention_mask: torch.Tensor, layers: Sequence[int]
    ) -> dict[int, torch.Tensor]:
        """Hidden states (B, L, hidden) of ``layers`` (0 = embeddings, ``self.layers`` = last) for ids
        and a 0/1 mask, both (B, L), padding on the right."""
        import torch.nn.functional as F

        w = self._weights
        shape = self.shape
        batch, length = input_ids.shape
        if length > shape.max_positions:
            raise PreconditionError(f"{length} word pieces, the encoder takes at most {shape.max_positions}")
        eps = shape.layer_norm_eps
        width = (shape.hidden_size,)

        x = F.embedding(input_ids, w["embeddings.word_embeddings.weight"])
        x = x + w["embeddings.token_type_embeddings.weight"][0]
        x = x + w["embeddings.position_embeddings.weight"][:length]
        x = F.layer_norm(x, width, w["embeddings.LayerNorm.weight"], w["embeddings.LayerNorm.bias"], eps)
        wanted = set(layers)
        out = {0: x} if 0 in wanted else {}
        # transformers passes no mask when nothing is padded, else a boolean (B, 1, L, L) one
        mask = None if bool(attention_mask.all()) else attention_mask.bool()[:, None, None, :]
        split = (batch, length, shape.heads, shape.head_size)
        for layer in range(shape.layers):

            def linear(path: str, inputs: torch.Tensor, layer: int = layer) -> torch.Tensor:
                return F.linear(inputs, w[_key(layer, f"{path}.weight")], w[_key(layer, f"{path}.bias")])

            def norm(path: str, inputs: torch.Tensor, layer: int = layer) -> torch.Tensor:
                return F.layer_norm(
                    inputs, width, w[_key(layer, f"{path}.weight")], w[_key(layer, f"{path}.bias")], eps
                )

            query = linear("attention.self.query", x).view(split).transpose(1, 2)
            key = linear("attention.self.key", x).view(split).transpose(1, 2)
            value = linear("attention.self.value", x).view(split).transpose(1, 2)
            attended = F.scaled_dot_product_attention(
                query, key, value, attn_mask=mask, scale=shape.head_size**-0.5
            )
            attended = attended.transpose(1, 2).contiguous().reshape(batch, length, -1).contiguous()
            x = norm("attention.output.LayerNorm", linear("attention.output.dense", attended) + x)
            inner = F.gelu(linear("intermediate.dense", x))
            x = norm("output.LayerNorm", linear("output.dense", inner) + x)
            if layer + 1 in wanted:
                out[layer + 1] = x
        return out
