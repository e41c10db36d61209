"""The controller: the per-tick message contract (`types`), sensor checks and conversion
(`sensing`), joint-motion observers (`motion`), the Kalman estimate of the tool-point force
(`estimator`), the dig path (`trajectory`), the ram-length servo loops (`servo`), the
valve-velocity residual (`residuals`), the safety supervisor (`safety`), the tick that composes
them (`loop`), the fixed-rate runners (`runner`), and the calibration file whose identified
machine and seal friction the force estimator can take (`calibration`)."""
