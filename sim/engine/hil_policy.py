"""The HIL lockstep's loss policy (one place; the command line and :mod:`sim.engine.hil` read it).

The truth waits for each cycle's command and re-sends the frame (re-signed) up to
:data:`RETRIES` times before aborting. The wait of attempt i is
min(:data:`TIMEOUT_S`, b · 2^i) with b = max(:data:`MIN_WAIT_S`, :data:`RTT_FACTOR` × the
median round trip of the last :data:`RTT_WINDOW` cycles) (b = TIMEOUT_S before the first
answer): a lost datagram costs a few round trips, not a full timeout, and a stalled flight side
still gets about (RETRIES − 5) · TIMEOUT_S before the run is aborted. With independent losses
of probability p on each leg, one attempt fails with q = 1 − (1 − p)²; a cycle aborts with
q^(RETRIES + 1): at 5 % loss q ≈ 0.098 and q²¹ ≈ 5e-22 a cycle; at 20 % loss q = 0.36 and
q²¹ ≈ 5e-10. Many short re-sends, not a few long ones, are what keep these small enough for a
run of thousands of cycles to finish. The worst case before an abort is at most
(RETRIES + 1) · TIMEOUT_S = 2.1 s for one cycle (about 1.7 s with the back-off's first waits).
Late and duplicated answers are told apart by the time they answer and skipped without waiting.
"""

TIMEOUT_S = 0.1
RETRIES = 20
MIN_WAIT_S = 0.005
RTT_FACTOR = 20.0
RTT_WINDOW = 64

#: Realtime HIL (``--pacing realtime``): the truth does not wait. A cycle's command must arrive
#: within this fraction of the (accelerated) wall period after its frame is sent; one that does
#: not is a deadline miss: the truth flies the last command it received (zero before the first)
#: and the answer, when it comes, is discarded as late. The rest of the period is the truth's
#: own propagation and the pacer's margin.
DEADLINE_FRACTION = 0.5
