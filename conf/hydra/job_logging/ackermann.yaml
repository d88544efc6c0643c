# The run's log, <run dir>/<command>.log: everything the run prints on the terminal (its
# outcome, notes, errors, progress), with times, and what libraries log. Only the file:
# the terminal already shows the printed lines, once.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(levelname)s] %(message)s'
handlers:
  file:
    class: logging.FileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
root:
  level: INFO
  handlers: [file]
disable_existing_loggers: false
