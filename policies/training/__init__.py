"""Training a learned whole-body policy of the paper's interface on this machine's CPUs.

The paper's stages at a scale two cores can do (docs/training.md):

* expert.py: the privileged expert, `loco-ik` on the operator's mapped targets h ahead;
* motions.py: the data, synthetic motions varied and real OMOMO clips, whole clips held out;
* rollout.py, dagger.py, delayed_stream.py, randomisation.py: DAgger in the server's own loop
  (lock-step, free base, the feedforward PD at the deployment eta), with light domain
  randomisation (masses, friction, sensor noise, stream delay);
* student_net.py, fit.py: the MLP on the student observation (197 or 233 floats) and its fitting;
* export.py, student_policy.py: the ONNX with its metadata, and `student[:PATH]` that runs it;
* train.py, evaluate.py, report.py: the run, its stays-up check, its log and curve.

Nothing here is imported by the server unless a student is built or trained (torch is needed
to train only).
"""
