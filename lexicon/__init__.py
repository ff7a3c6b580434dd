"""Word lexicons in Valence-Arousal-Dominance space (SPEC §5-§7). Imports only numpy.

``load_lexicon()`` gives the bundled Warriner et al. (2013) norms; users may add the NRC VAD Lexicon
(never shipped) or their own tables with ``register_lexicon``. Words map to E = [-1, 1]^3 by
z-scoring each dimension over the lexicon (population std) and applying tanh.
"""

from lexicon.emotions import EVALUATION_EMOTIONS, EVALUATION_PAIRS, emotion_vad, evaluation_emotions
from lexicon.loaders import (
    NRC_ATTRIBUTION,
    NRC_V1_ANCHOR_MEAN,
    NRC_V1_ANCHOR_STD,
    WARRINER_ATTRIBUTION,
    WARRINER_PATH,
    Reporter,
    detect_kind,
    load_csv,
    load_file,
    load_nrc,
    load_warriner,
)
from lexicon.registry import (
    RegisteredLexicon,
    data_dir,
    load_lexicon,
    register_lexicon,
    registered_lexicons,
    unregister_lexicon,
)
from lexicon.words import (
    LEMMA_RULES,
    Lexicon,
    WordLookup,
    emotive_mask,
    emotive_points,
    emotive_words,
    map_to_vad,
)

__all__ = [
    "EVALUATION_EMOTIONS",
    "EVALUATION_PAIRS",
    "LEMMA_RULES",
    "NRC_ATTRIBUTION",
    "NRC_V1_ANCHOR_MEAN",
    "NRC_V1_ANCHOR_STD",
    "WARRINER_ATTRIBUTION",
    "WARRINER_PATH",
    "Lexicon",
    "RegisteredLexicon",
    "Reporter",
    "WordLookup",
    "data_dir",
    "detect_kind",
    "emotion_vad",
    "emotive_mask",
    "emotive_points",
    "emotive_words",
    "evaluation_emotions",
    "load_csv",
    "load_file",
    "load_lexicon",
    "load_nrc",
    "load_warriner",
    "map_to_vad",
    "register_lexicon",
    "registered_lexicons",
    "unregister_lexicon",
]
