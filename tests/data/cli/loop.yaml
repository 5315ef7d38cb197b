# Two algebraic loops through the sum: s -> k -> s and s -> k2 -> s.
blocksim: 1
name: loop
blocks:
  r: {type: Step}
  s: {type: Sum, signs: "+--"}
  k: {type: Gain, K: 2}
  k2: {type: Gain, K: 3}
connections:
  - r.out -> s.in1
  - s.out -> k.in, k2.in
  - k.out -> s.in2
  - k2.out -> s.in3
