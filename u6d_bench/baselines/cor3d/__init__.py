"""3DCor: the paper's network baseline (backbone + SPN + OSCN + PROSAC) in pure PyTorch.

Gou et al., "Unseen Object 6D Pose Estimation: A Benchmark and Baselines" (2022): a shared
sparse-voxel ResUNet embeds the object model and the scene; the segmentation head (SPN)
finds the object in the scene from [mean object feature || scene point feature]; the
correspondence head (OSCN) scores (object point, scene point) pairs; PROSAC turns the
confident pairs into a pose.

Modules (torch is imported only inside this subpackage, and only where needed):

- :mod:`.sparse`      hashed sparse voxel convolution (27-offset rulebook, stride-2 down/up)
- :mod:`.network`     ResUNet backbone, residual-MLP heads, the model and its checkpoints
- :mod:`.cloud`       depth -> coloured point cloud, voxel downsampling (numpy)
- :mod:`.segment`     SPN post-processing: heatmap image, smoothing, Otsu, components (numpy)
- :mod:`.pairs`       training labels and positive/negative pairs under symmetry (numpy)
- :mod:`.data`        training samples from BOP-layout directories, augmentation
- :mod:`.training`    loss and the training loop (checkpoints, resume, loss log)
- :mod:`.inference`   segment -> sample pairs -> PROSAC
- :mod:`.estimator`   the ``3dcor`` Estimator plugin

The shipped checkpoint is ``weights/cor3d_clutter.pt`` (fine-tuned on procedural shapes in
clutter; the first, ``weights/cor3d_synth.pt``, is kept for comparison; see
``docs/baselines.md``, 3DCor).
"""
