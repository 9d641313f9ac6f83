# What an agent stores and plans from with the CPU extractor (configs/slots/dinosaur_2d_cpu.yaml)
# on the 2D tasks, found for COMET on Object Goal (docs/decisions.md, "Training") and
# given unchanged to every algorithm that reads slots, so that they see the same inputs.
# Layer it over a task's config and pass the extractor: slots.extractor=PATH.
slots:
  vector_scale: 0.1  # the vectors at full size outweigh the positions in each token
  appearance: true  # each slot's mask colour, size and moments: what the object is
  # every 2D task has five objects (the agent among them) and one background slot
  overrides: [num_slots=6]
