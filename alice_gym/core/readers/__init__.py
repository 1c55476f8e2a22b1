"""The demonstration readers: shared text helpers, the CSV reader and the LIBERTY reader.

The readers return plain parsed fields (:class:`~alice_gym.core.readers.text.ParsedDemonstration`)
and never build a :class:`~alice_gym.core.demonstration.Demonstration`: that is done in one
place, :func:`alice_gym.core.demonstration.build_demonstration`.
"""
