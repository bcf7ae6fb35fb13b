"""The synthetic data engine: object- and scene-level samples with CCM supervision, their
shards and torch Dataset, and benchmark case folders (docs/conventions.md "On-disk formats")."""
