"""Corpora of bodies in correspondence: generate one, its folder format, report on it.

- :mod:`~model_builder.corpus.schema`: the corpus folder (``<id>.ply``,
  ``attributes.csv``, ``corpus.json``): its one writer, reader and validator;
- :mod:`~model_builder.corpus.twins`: the real people a generated corpus
  reproduces (the shipped ANSUR II sample), their file;
- :mod:`~model_builder.corpus.controls`, :mod:`~model_builder.corpus.solver`:
  the MakeHuman modifiers solved for and drawn; one body solved;
- :mod:`~model_builder.corpus.work`: solved bodies kept so a run resumes;
- :mod:`~model_builder.corpus.generate`: the corpus of twins, in parallel;
- :mod:`~model_builder.corpus.report`: requested vs achieved, corpus vs population.
"""

from model_builder.corpus.controls import age_modifier
from model_builder.corpus.generate import DEFAULT_N, generate_corpus
from model_builder.corpus.schema import (Corpus, CorpusRow, load_corpus, read_attributes,
                                         read_manifest, write_corpus)
from model_builder.corpus.solver import BodySolver, Subject, make_subject
from model_builder.corpus.twins import Twins, build_twins, read_twins, select_twins

__all__ = ["DEFAULT_N", "BodySolver", "Corpus", "CorpusRow", "Subject", "Twins", "age_modifier",
           "build_twins", "generate_corpus", "load_corpus", "make_subject", "read_attributes",
           "read_manifest", "read_twins", "select_twins", "write_corpus"]
