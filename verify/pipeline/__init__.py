"""Pipeline plumbing: the stage runner and its input-hash stamps (:mod:`.runner`), the stages
themselves (:mod:`.stages`), the stamp check (:mod:`.stampcheck`) and the CI gate
(:mod:`.gate`). The only layer that may import every other."""
