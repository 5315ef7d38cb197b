blocksim: 1
blocks:
  s: {subsystem: /etc/passwd}
