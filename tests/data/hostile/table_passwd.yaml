blocksim: 1
blocks:
  t: {type: FromTable, path: /etc/passwd}
