# Makefile of an exported flexbeam controller (generated folder): `make` builds the controller
# library and the software-in-the-loop example; `make run` writes example.csv.
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -pedantic
# the controller's real type (flexbeam export --float): -DFLEXBEAM_FLOAT for float
FLEXBEAM_DEFINES =
CONTROLLER = propagate.c inner.c locate.c controller.c status.c flexbeam_controller_data.c
PLANT = sim.c flexbeam_plant_data.c

.PHONY: all run clean rt-demo
all: example

libflexbeam_controller.a: $(CONTROLLER:.c=.o)
	$(AR) rcs $@ $^

example: example.o $(PLANT:.c=.o) libflexbeam_controller.a
	$(CC) $(CFLAGS) -o $@ example.o $(PLANT:.c=.o) libflexbeam_controller.a -lm

%.o: %.c flexbeam.h flexbeam_sim.h flexbeam_controller_data.h flexbeam_plant_data.h
	$(CC) $(CFLAGS) $(FLEXBEAM_DEFINES) -c $< -o $@

run: example
	./example --out example.csv

clean:
	rm -f *.o libflexbeam_controller.a example example.csv flexbeam-rt flexbeam-rt.csv

# the real-time runner (POSIX threads; C11 atomics)
flexbeam-rt: flexbeam_rt.c $(PLANT:.c=.o) libflexbeam_controller.a flexbeam.h flexbeam_sim.h flexbeam_controller_data.h flexbeam_plant_data.h
	$(CC) -std=c11 -O2 -Wall -Wextra -pedantic $(FLEXBEAM_DEFINES) -pthread -o $@ flexbeam_rt.c $(PLANT:.c=.o) libflexbeam_controller.a -lm

rt-demo: flexbeam-rt
	./flexbeam-rt --duration 10 --square 0,0.4,1 --out flexbeam-rt.csv || test $$? -eq 3   # 3: deadline misses (reported)
