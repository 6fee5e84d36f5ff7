"""Interrupt model: vector table, one ISR at a time, priority, latency."""

from firmware_model.interrupts import VECTORS, InterruptController


def test_vector_numbers_as_the_datasheet():
    assert VECTORS["TIMER1_CAPT"] == 11
    assert VECTORS["USART_RX"] == 19 and VECTORS["USART_UDRE"] == 20 and VECTORS["USART_TX"] == 21
    assert sorted(VECTORS.values()) == list(range(1, 27))


def test_lowest_vector_wins_when_both_pending():
    ic = InterruptController()
    ic.service(0, 19, 100)  # busy until 101
    reqs = [(50, VECTORS["USART_UDRE"]), (60, VECTORS["USART_RX"]), (200, VECTORS["TIMER1_CAPT"])]
    assert ic.choose(reqs, ic.busy_until) == 1


def test_earliest_request_when_cpu_free():
    reqs = [(500, VECTORS["TIMER1_CAPT"]), (100, VECTORS["USART_UDRE"])]
    assert InterruptController.choose(reqs, 0) == 1


def test_latency_and_one_main_instruction_between_isrs():
    ic = InterruptController()
    end1 = ic.service(0, 19, 65)
    assert end1 == 65
    end2 = ic.service(10, 20, 61)  # requested while the first ran
    assert end2 == 66 + 61  # starts after RETI + one main instruction
    st = ic.stats()
    assert st["USART_UDRE"].max_latency == 66 - 10 + 7
    assert st["USART_RX"].max_latency == 7
    assert ic.isr_cycles == 126
    assert ic.load_ppm(1260) == 100_000
