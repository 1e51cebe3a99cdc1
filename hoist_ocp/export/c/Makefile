# Build the exported hoist model (C99, no other dependency) and the example program (C99, and
# POSIX threads unless THREADS=0).
CC ?= cc
CFLAGS ?= -O2 -Wall -Werror -std=c99
# THREADS=1: the example factorises ahead on a second POSIX thread; THREADS=0: plain C99, serial
THREADS ?= 1
ifeq ($(THREADS),1)
EXAMPLE_FLAGS = -DHOIST_THREADS -pthread
endif
LDLIBS = -lm

all: example libhoist.so

example: example_main.o hoist.o hoist_model.o
	$(CC) $(CFLAGS) $(EXAMPLE_FLAGS) -o $@ $^ $(LDLIBS)

example_main.o: example_main.c hoist.h hoist_model.h
	$(CC) $(CFLAGS) $(EXAMPLE_FLAGS) -c -o $@ $<

libhoist.so: hoist.c hoist_model.c
	$(CC) $(CFLAGS) -fPIC -shared -o $@ $^ $(LDLIBS)

%.o: %.c hoist.h hoist_model.h
	$(CC) $(CFLAGS) -c -o $@ $<

run: example
	./example > paper_case.csv

clean:
	rm -f example libhoist.so *.o paper_case.csv

.PHONY: all run clean
