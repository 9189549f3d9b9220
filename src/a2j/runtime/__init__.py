"""A model as a runner: every runtime that runs A2J (forward pass + in-graph decoding), and what
makes a model runnable at a precision.

Modules, bottom up: ``registry`` (backend names and facts, torch-free: the command line's choices),
``runner`` (the one ``Runner``, ``run_batched``, the timers), ``export`` (ONNX / TorchScript with
the decoding inside, ONNX Runtime sessions and int8), ``openvino`` (IR, sessions, NNCF int8),
``evalset`` (rendered labelled crops), ``accuracy`` (the accuracy rule of low-precision files),
``mixed`` (the mixed int8 recipe), ``lowprec`` (checked bf16 / int8 export), ``runners``
(``build_runner`` for a model, ``file_runner`` for an exported file, ``fastest_runner`` for
``--backend auto``, and ``open_runner``, the one way from a file to a runner), ``benchmark``
(``a2j benchmark model``), ``accuracy_report`` (``a2j benchmark accuracy``). Applying a runner to
frames is :mod:`a2j.inference`'s job. Submodules are imported on use, so ``import a2j.runtime`` stays light.
"""
