"""Scale-out: sharded, resumable feature computation on a local or a Ray engine (issue #8)."""
