# triplanes — fitted triplanes with the decoder that reads them (docs/conventions.md).
kind: triplanes
form: folder
required: [triplanes.h5]
files:
  triplanes.h5: >-
    /planes float32 [N, 3, C, R, R] (planes xy, xz, yz; plane uv stored row u,
    column v; chunked one shape per chunk), /ids, /domains, /splits (fixed-length
    strings), /decoder/<name> (the occupancy decoder's weights: fourier.basis,
    fc1, fc2, fc3, out), root attributes R, C, fourier_features, hidden, bound
    (0.55: the planes cover [-bound, bound]^2), loss ("l2": the decoder gives
    occupancy; "bce": a logit), plane_order ("xy,xz,yz")
  fits.tsv: "id, domain, split, stage (A: fitted with the decoder, B: to the fixed decoder), loss, iou (held-out uniform points)"
  rejects.tsv: id, file, reason for every shape left out
