"""Corpora of bodies in correspondence: generate one, its folder format, report on it.

- :mod:`~model_builder.corpus.schema`: the corpus folder (``<id>.ply``,
  ``attributes.csv``, ``corpus.json``): its one writer, reader and validator;
- :mod:`~model_builder.corpus.generate`: a synthetic population from the
  MakeHuman assets and the population statistics;
- :mod:`~model_builder.corpus.report`: requested vs achieved, corpus vs population.
"""

from model_builder.corpus.generate import (BodySolver, Subject, age_modifier, draw_request,
                                           generate_corpus, make_subject)
from model_builder.corpus.schema import (Corpus, CorpusRow, load_corpus, read_attributes,
                                         read_manifest, write_corpus)

__all__ = ["BodySolver", "Corpus", "CorpusRow", "Subject", "age_modifier", "draw_request",
           "generate_corpus", "load_corpus", "make_subject", "read_attributes", "read_manifest",
           "write_corpus"]
