"""Evaluation of localizers the paper's way (``navsvc eval``) and the model card (``navsvc card``).

The package imports nothing, so that registering ``navsvc eval`` (:mod:`.cli`) imports neither NumPy nor OpenCV:
import the module that holds a name (:mod:`.ul14_eval`: ``evaluate_ul14``, ``EvalRun``, ...; :mod:`.errors`:
``EvalError``; :mod:`.card`, :mod:`.guard`, ...).
"""
