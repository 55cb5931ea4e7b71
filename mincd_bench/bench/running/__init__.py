"""Running: one run executed and its record written (``execute.run_and_write``, under the locks of
``lock``), a training and a test through Lightning (``harness``; the Trainer's settings in
``trainer_settings``; atomic, resumable checkpoints in ``checkpoints``; committed stage-2 weights in
``stage2``), a table's runs launched locally, per GPU or on SLURM (``launchers``, ``placement``,
``progress``), and the MATR trunk pretrained (``pretrain``)."""
